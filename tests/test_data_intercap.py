"""The intercap reader on tiny InterCap-layout trees: camera frame, centred templates, hand PCA."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from fixtures.behave_tree import INTERCAP_R, INTERCAP_T, box_template, silhouette, write_body_model, write_intercap_tree
from scipy.spatial.transform import Rotation

from tho import registry
from tho.data import check_dataset

Rc = Rotation.from_rotvec(INTERCAP_R).as_matrix()


@pytest.fixture(scope="module")
def body_dir(tmp_path_factory):
    return write_body_model(tmp_path_factory.mktemp("bm"), model_type="smplx")


def datamodule(root, body_dir, **options):
    node = {
        "name": "intercap",
        "root": str(root),
        "num_workers": 0,
        "batch_size": 1,
        "clip_len": 4,
        "crop": {"size": 32},
        "image_size": [64, 48],
        "min_frames": 4,
        **options,
    }
    return registry.build("datamodule", node, path="data", body_model_cfg={"name": "smplx", "model_dir": str(body_dir)})


@pytest.mark.parametrize("per_frame_dicts", [False, True])
def test_ground_truth_in_the_camera_frame(tmp_path, body_dir, per_frame_dicts):
    world = write_intercap_tree(tmp_path, per_frame_dicts=per_frame_dicts)
    dm = datamodule(tmp_path, body_dir)
    (train,) = dm.records("train")
    (test,) = dm.records("test")  # subject 09
    assert (train.name, test.name) == ("01_03_Seg_0", "09_03_Seg_1")
    assert train.category == "intercap_football" and train.gender == "male" and len(train) == 10
    m = world["01_03_Seg_0"]
    body = dm.body_model
    n = len(train)
    rot = torch.from_numpy(
        Rotation.from_rotvec(m["poses"][:, :66].reshape(-1, 3)).as_matrix().reshape(n, 22, 3, 3)
    ).float()
    betas = torch.from_numpy(np.broadcast_to(m["betas"][0], (n, 10)).copy()).float()
    ref = body(
        rot[None, :, 0], rot[None, :, 1:], betas[None], torch.from_numpy(m["trans"]).float()[None], torch.tensor([1])
    )
    g = train.gt
    got = body(
        *(torch.from_numpy(x)[None] for x in (g.global_orient, g.body_pose, g.betas, g.transl)), torch.tensor([1])
    )
    np.testing.assert_allclose(got.vertices[0], ref.vertices[0].numpy() @ Rc.T + INTERCAP_T, atol=1e-5)
    # the file's template is not centred: the centred template with the loaded pose is the same mesh
    template = dm.object_template(train.category)
    np.testing.assert_allclose(template.verts.mean(0), 0, atol=1e-6)
    file_verts = box_template().vertices
    R_o = Rotation.from_rotvec(m["angles"]).as_matrix()
    expected = (np.einsum("vc,tdc->tvd", file_verts, R_o) + m["obj_trans"][:, None]) @ Rc.T + INTERCAP_T
    posed = np.einsum("vc,tdc->tvd", template.verts, g.obj_R) + g.obj_T[:, None]
    np.testing.assert_allclose(posed, expected, atol=1e-5)
    mask = cv2.imread(train.object_mask_paths[3], cv2.IMREAD_GRAYSCALE) > 127
    drawn = silhouette(posed[3], box_template().faces, train.K.astype(np.float64)) > 127
    assert (mask & drawn).sum() / (mask | drawn).sum() > 0.97
    # hand PCA (zeros) plus the model's hand mean (0.1 left, -0.1 right in the stand-in file)
    left = Rotation.from_rotvec(np.full(3, 0.1)).as_matrix()
    np.testing.assert_allclose(g.hand_pose[:, :15], np.broadcast_to(left, (n, 15, 3, 3)), atol=1e-5)
    np.testing.assert_allclose(g.hand_pose[:, 15:], np.broadcast_to(left.T, (n, 15, 3, 3)), atol=1e-5)
    item = dm.dataset("test")[0]
    assert item["crops"].shape == (9, 5, 32, 32) and item["category"] == "intercap_football"


def test_missing_fits_and_masks_are_counted(tmp_path, body_dir):
    write_intercap_tree(tmp_path, {"01_03_Seg_0": 10, "02_03_Seg_0": 6, "09_03_Seg_1": 9})
    (tmp_path / "RGBD_Images/01/03/Seg_0/Frames_Cam1/mask/00004_object.png").unlink()
    (tmp_path / "Res/02/03/Seg_0/res_2.pkl").unlink()
    dm = datamodule(tmp_path, body_dir)
    assert [r.name for r in dm.records("train")] == ["01_03_Seg_0"]
    stats = {s.name: s for s in dm.stats["train"]}
    assert stats["01_03_Seg_0"].skipped == {"no object mask": 1} and "res_2.pkl" in stats["02_03_Seg_0"].error
    assert dm.records("train")[0].source_index.tolist() == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    report = check_dataset(tmp_path, "intercap", image_size=[64, 48])
    assert report.exit_code == 0 and "no object mask 1" in report.format()
    for which in ("first", "second", "third"):
        (tmp_path / f"Data/calibration_{which}/Color.json").unlink()
    assert check_dataset(tmp_path, "intercap").exit_code == 1
