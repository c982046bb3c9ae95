"""The masks InterCap's release lacks (``tho data prepare intercap ROOT``).

InterCap ships no masks: its authors segment the people themselves (PointRend, see the README of
github.com/YinghaoHuang91/InterCap) and StackFLOW renders the object masks from the fits
(huochf/StackFLOW, scripts/render_obj_coor_maps.py). Here, per camera frame:

- the object mask is rendered from the object fit (the centred template posed by the ground
  truth) with THO's rasteriser (:mod:`tho.vis.raster`), occluded by the SMPL-X body of the fit
  (one depth test over both meshes), so it is the object's *visible* silhouette;
- the human mask is copied from the user's segmentation folder (``human_masks``, laid out as
  ``RGBD_Images``) when given, else rendered from the SMPL-X fit in the same pass (the fit, not the
  person: hair, loose clothes and fitting errors differ from a segmentation).

Both are written where the reader looks, ``Frames_Cam<c>/mask/<frame>_{human,object}.png``
(0 / 255). A sequence's masks are rendered into ``Frames_Cam<c>/.mask-partial/`` and moved into
``mask/`` only when all of them are done, so an interrupted run leaves no half-written file and no
half-done sequence; masks that exist are kept unless ``force``. Lens distortion is ignored, as by
the reader. Time: one rasterisation of body and object per frame, measured 0.40-0.43 s at
1920x1080 for a mesh of SMPL-X's face count on one core of a loaded machine.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Optional, Sequence

import cv2
import numpy as np
import torch

from tho.body_model import gender_index
from tho.data.check import decode
from tho.registry import make_config
from tho.vis.raster import concat_meshes, rasterize, render_masks

HUMAN_NAMES = ("{f}_person", "{f}_human", "{f}_mask", "{f}")
PARTIAL = ".mask-partial"


def find_human_mask(folder: Path, stem: str) -> Optional[Path]:
    """The user's mask of frame ``stem`` in ``folder`` (``Frames_Cam<c>`` of their segmentation)."""
    for sub in ("mask", ""):
        for name in HUMAN_NAMES:
            for ext in (".png", ".jpg"):
                p = folder / sub / (name.format(f=stem) + ext)
                if p.is_file():
                    return p
    return None


def _write(path: Path, mask: np.ndarray) -> None:
    if not cv2.imwrite(str(path), np.where(mask, 255, 0).astype(np.uint8)):
        raise OSError(f"cannot write {path}")


def render_sequence(dm, reader, seq: str, *, human_masks: str = "", force: bool = False) -> tuple[int, int]:
    """Render (or copy) the missing masks of ``seq``; returns (frames written, frames kept)."""
    records, _ = reader.scan(seq, with_gt=True, require_masks=False)
    if not records:
        raise ValueError("no frame with an image and a fit")
    record = records[0]
    H, W = decode(record.image_paths[0]).shape[:2]  # masks of the images' own size
    todo = [
        t
        for t in range(len(record))
        if force or not (os.path.isfile(record.human_mask_paths[t]) and os.path.isfile(record.object_mask_paths[t]))
    ]
    if not todo:
        return 0, len(record)
    cam_dir = Path(record.image_paths[0]).parent.parent
    user_dir = None
    if human_masks:
        sub, obj, segment = reader.parse(seq)
        user_dir = Path(human_masks) / sub / obj / segment / cam_dir.name
    partial = cam_dir / PARTIAL
    shutil.rmtree(partial, ignore_errors=True)  # what an interrupted run left
    partial.mkdir(parents=True)
    gt = record.gt
    body = dm.body_model
    template = dm.object_template(record.category)
    faces_h = body.faces.numpy()
    K = record.K.astype(np.float64)
    gender = torch.tensor([gender_index(record.gender)])
    chunk = 32
    try:
        for start in range(0, len(todo), chunk):
            idx = np.asarray(todo[start : start + chunk])
            with torch.no_grad():
                hand = None if gt.hand_pose is None else torch.from_numpy(gt.hand_pose[idx])[None]
                verts = body(
                    *(torch.from_numpy(getattr(gt, k)[idx])[None] for k in ("global_orient", "body_pose", "betas", "transl")),
                    gender,
                    hand,
                ).vertices[0].numpy()
            for i, t in enumerate(idx):
                obj_verts = template.verts @ gt.obj_R[t].T + gt.obj_T[t]
                v, f, ids = concat_meshes([(verts[i], faces_h), (obj_verts, template.faces)])
                human, obj = render_masks(rasterize(v, f, K, W, H), ids, 2)
                stem = record.frame_ids[t]
                if user_dir is not None:
                    path = find_human_mask(user_dir, stem)
                    if path is None:
                        raise FileNotFoundError(
                            f"--human-masks: no mask of {seq} frame {stem} in {user_dir} "
                            f"(tried mask/{stem}_person.png, {stem}_human.png, {stem}.png, ... and .jpg)"
                        )
                    user = decode(str(path), grayscale=True)
                    if user.shape[0] * W != user.shape[1] * H:
                        raise ValueError(f"{path} is {user.shape[1]}x{user.shape[0]}, the image {W}x{H}")
                    human = cv2.resize(user, (W, H), interpolation=cv2.INTER_NEAREST) > 127
                _write(partial / Path(record.human_mask_paths[t]).name, human)
                _write(partial / Path(record.object_mask_paths[t]).name, obj)
        masks = cam_dir / "mask"
        masks.mkdir(exist_ok=True)
        for p in sorted(partial.iterdir()):
            os.replace(p, masks / p.name)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return len(todo), len(record)


def prepare_masks(
    root: str,
    *,
    body_models: str,
    human_masks: str = "",
    camera: int = 1,
    sequences: Optional[Sequence[str]] = None,
    force: bool = False,
    **options,
) -> int:
    """Write the masks of every sequence (or of ``sequences``) of the InterCap tree at ``root``."""
    from .intercap import InterCapConfig, InterCapDataModule

    cfg = make_config(InterCapConfig, {"root": root, "camera": camera, "min_frames": 1, **options}, "data")
    dm = InterCapDataModule(cfg, body_model_cfg={"name": "smplx", "model_dir": body_models})
    reader = dm.reader()
    names = reader.available()
    if sequences:
        unknown = sorted(set(sequences) - set(names))
        if unknown:
            raise ValueError(f"--sequence {unknown[0]}: no such sequence under {reader.path(cfg.images_dir)}")
        names = [n for n in names if n in set(sequences)]
    failed = 0
    for seq in names:
        try:
            written, total = render_sequence(dm, reader, seq, human_masks=human_masks, force=force)
        except (FileNotFoundError, ValueError) as exc:
            print(f"[tho] {seq}: not prepared: {exc}")
            failed += 1
            continue
        print(f"[tho] {seq}: {written} of {total} frames' masks written" + ("" if written else " (all there)"))
    print(f"[tho] masks of {len(names) - failed} of {len(names)} sequences ready under */Frames_Cam{camera}/mask/")
    return 1 if failed else 0
