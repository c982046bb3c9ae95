"""A user's frames, masks, intrinsics and object template as `tho predict` reads them."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from tho.predict.frames import InputError, default_intrinsics, find_masks, parse_intrinsics, read_frames
from tho.predict.inputs import object_category
from tho.vis.video import VideoWriter


def image(path: Path, value: int = 0, size: tuple[int, int] = (8, 6)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((size[1], size[0], 3), value, np.uint8))
    return path


def test_frames_folder_in_numeric_order(tmp_path):
    for name in ("10", "2", "1"):
        image(tmp_path / "f" / f"{name}.png")
    frames = read_frames(tmp_path / "f", tmp_path / "work")
    assert frames.ids == ["1", "2", "10"] and frames.size == (8, 6) and frames.fps is None
    image(tmp_path / "f" / "002.jpg")
    with pytest.raises(InputError, match="are the same frame"):
        read_frames(tmp_path / "f", tmp_path / "work")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="has no images"):
        read_frames(tmp_path / "empty", tmp_path / "work")


def test_a_video_is_decoded_into_numbered_frames(tmp_path):
    with VideoWriter(tmp_path / "v.mp4", 25) as video:
        for i in range(4):
            video.write(np.full((6, 8, 3), 60 * i, np.uint8))
    frames = read_frames(tmp_path / "v.mp4", tmp_path / "work", progress=False)
    assert frames.ids == ["000000", "000001", "000002", "000003"] and frames.fps == pytest.approx(25)
    assert abs(int(cv2.imread(frames.paths[2]).mean()) - 120) <= 3
    (tmp_path / "broken.mp4").write_bytes(b"not a video")
    with pytest.raises(InputError, match="broken.mp4"):
        read_frames(tmp_path / "broken.mp4", tmp_path / "work2", progress=False)
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="folder of images or a video"):
        read_frames(tmp_path / "notes.txt", tmp_path / "work3")


def test_masks_in_either_layout_matched_by_number(tmp_path):
    ids = ["000000", "000001", "000002"]
    for i in range(3):
        image(tmp_path / "a" / f"{i}_human.png")
        image(tmp_path / "a" / f"{i:03d}_object.jpg")
        image(tmp_path / "b" / "human" / f"{i:06d}.png")
        image(tmp_path / "b" / "object" / f"{i}.png")
    human, obj = find_masks(tmp_path / "a", ids)
    assert [Path(p).name for p in human] == ["0_human.png", "1_human.png", "2_human.png"]
    assert [Path(p).name for p in obj] == ["000_object.jpg", "001_object.jpg", "002_object.jpg"]
    human, obj = find_masks(tmp_path / "b", ids)
    assert Path(human[1]).name == "000001.png" and Path(obj[2]).parent.name == "object"

    with pytest.raises(InputError, match=r"1 of 4 frames have no human mask, e\.g\. 000003"):
        find_masks(tmp_path / "a", ids + ["000003"])
    with pytest.raises(InputError, match="belong to no frame, e.g. 2"):
        find_masks(tmp_path / "a", ids[:2])
    image(tmp_path / "b" / "1_human.png")
    with pytest.raises(InputError, match="both the human mask of frame 1"):
        find_masks(tmp_path / "b", ids)
    (tmp_path / "c").mkdir()
    with pytest.raises(InputError, match="no mask found.*_human.png"):
        find_masks(tmp_path / "c", ids)


def test_intrinsics_given_or_as_gvhmr_estimates_them(tmp_path):
    np.testing.assert_allclose(parse_intrinsics("500,510,320.5,240"), [[500, 0, 320.5], [0, 510, 240], [0, 0, 1]])
    behave = tmp_path / "calibration.json"
    behave.write_text(json.dumps({"color": {"fx": 979.8, "fy": 979.8, "cx": 1019.0, "cy": 779.5, "width": 2048}}))
    assert parse_intrinsics(str(behave))[0, 2] == pytest.approx(1019.0)
    full = tmp_path / "K.json"
    full.write_text(json.dumps({"K": [[100, 0, 50], [0, 100, 40], [0, 0, 1]]}))
    assert parse_intrinsics(str(full))[1, 2] == 40
    with pytest.raises(InputError, match="fx,fy,cx,cy"):
        parse_intrinsics("1,2,3")
    with pytest.raises(InputError, match="positive"):
        parse_intrinsics("-1,2,3,4")
    K = default_intrinsics(640, 480)
    assert K[0, 0] == K[1, 1] == pytest.approx(800.0) and (K[0, 2], K[1, 2]) == (320.0, 240.0)


def test_a_template_file_is_centred_and_its_offset_kept(tmp_path):
    box = trimesh.creation.box(extents=(0.2, 0.1, 0.4))
    box.apply_translation((1.0, -2.0, 0.5))
    path = tmp_path / "thing.ply"
    box.export(path)
    category, root = object_category(str(path), {"data": {"name": "synthetic"}}, None, 0.5)
    template = category.template(root, 8)
    assert category.name == "thing" and len(template.points) == 8
    np.testing.assert_allclose(template.verts.mean(0), 0, atol=1e-6)
    np.testing.assert_allclose(template.offset, np.array([1.0, -2.0, 0.5]) * 0.5, atol=1e-6)
    with pytest.raises(FileNotFoundError, match="no such mesh file"):
        object_category(str(tmp_path / "missing.obj"), {"data": {}}, None, 1.0)
