"""``tho predict``'s files, each written whole or not at all.

Every file is first written inside ``OUT/.partial/`` and moved to its place by ``os.replace``
(atomic on one filesystem) once complete, so a killed run leaves only finished files in ``OUT``;
the staging folder is emptied when the next run starts and removed when a run ends. Before its
first file, a run removes an earlier run's files from ``OUT`` (the names below): results never mix.

``predictions.npz`` holds per-frame results (keys below, :data:`NPZ_KEYS`) and
``predictions.json`` describes them, with the conventions and where the inputs came from.
Meshes, when asked for, are ``meshes/<index>_human.<ext>`` and ``meshes/<index>_object.<ext>``
(trimesh; ``ply`` or ``glb``), ``<index>`` being the frame's position (``frame_ids`` maps it to
the frame's name).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from tho.geometry import np_matrix_to_axis_angle

from .pipeline import Prediction

STAGING = ".partial"
OUTPUTS = ("predictions.npz", "predictions.json", "overlay.mp4", "side_view.mp4", "contact_heatmap.png", "trajectories.png")
MESH_PATTERNS = ("meshes/*_human.ply", "meshes/*_object.ply", "meshes/*_human.glb", "meshes/*_object.glb")
CONVENTIONS = (
    "Camera = world frame (OpenCV: x right, y down, z forward), metres. Human mesh = "
    "LBS(pose, betas) + transl of the checkpoint's body model (SMPL family, flat hands). Object "
    "vertices = obj_template_verts @ obj_R.T + obj_T, the template centred at its vertex mean: a "
    "file template's original coordinates are obj_template_verts + obj_template_offset."
)
# key -> (shape, meaning); shapes in frames T, vertices V / Vo, joints J, human tokens N_h
NPZ_KEYS: dict[str, tuple[str, str]] = {
    "frame_ids": ("[T]", "frame names (dataset frame ids, or file stems / numbers of the user's frames)"),
    "gender": ("[]", "body-model gender"),
    "K": ("[3, 3]", "camera intrinsics of the full image"),
    "image_size": ("[2]", "(W, H) of the frames"),
    "global_orient": ("[T, 3]", "root orientation, axis-angle"),
    "body_pose": ("[T, 63]", "21 body-joint rotations, axis-angle, SMPL order"),
    "betas": ("[T, 10]", "shape coefficients"),
    "transl": ("[T, 3]", "root translation (mesh = LBS + transl, no root re-centring)"),
    "obj_R": ("[T, 3, 3]", "object rotation"),
    "obj_T": ("[T, 3]", "object translation"),
    "init_obj_R": ("[T, 3, 3]", "object rotation of the vertex encoder's initialisation (Sec. 3.2)"),
    "init_obj_T": ("[T, 3]", "object translation of the initialisation"),
    "prior_global_orient": ("[T, 3]", "human prior (GVHMR or oracle): root orientation, axis-angle"),
    "prior_body_pose": ("[T, 63]", "human prior: body pose, axis-angle"),
    "prior_betas": ("[T, 10]", "human prior: shape"),
    "prior_transl": ("[T, 3]", "human prior: translation"),
    "obj_template_verts": ("[Vo, 3]", "the centred object template"),
    "obj_template_faces": ("[Fo, 3]", "its triangles"),
    "obj_template_offset": ("[3]", "mean subtracted from the (scaled) template file's vertices"),
    "human_token_indices": ("[N_h]", "body-model vertices of the human tokens"),
    "contact": ("[T, N_h]", "SCAT's HI attention per human token, mean over object queries (Fig. 5)"),
    "vertices": ("[T, V, 3]", "human mesh vertices (with --vertices)"),
    "joints": ("[T, J, 3]", "body-model joints, 0 = pelvis (with --vertices)"),
    "obj_vertices": ("[T, Vo, 3]", "object mesh vertices (with --vertices)"),
}


class Staging:
    """Atomic outputs under ``out``: ``with staging.file("a/b.png") as tmp: write tmp``."""

    def __init__(self, out: str | os.PathLike):
        self.out = Path(out)
        self.dir = self.out / STAGING
        shutil.rmtree(self.dir, ignore_errors=True)  # leftovers of a killed run
        self.dir.mkdir(parents=True)
        self.written: list[Path] = []

    def _clear_previous(self) -> None:
        """An earlier run's results must not mix with this run's (e.g. meshes it does not write);
        they go when this run writes its first file, so that bad input leaves them alone."""
        for name in OUTPUTS:
            (self.out / name).unlink(missing_ok=True)
        for pattern in MESH_PATTERNS:
            for old in self.out.glob(pattern):
                old.unlink()

    @contextlib.contextmanager
    def file(self, relpath: str) -> Iterator[Path]:
        """A temporary path with the final name's suffix; moved to ``out/relpath`` on success."""
        tmp = self.dir / relpath
        tmp.parent.mkdir(parents=True, exist_ok=True)
        try:
            yield tmp
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        if not self.written:
            self._clear_previous()
        final = self.out / relpath
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, final)
        self.written.append(final)

    def write_bytes(self, relpath: str, data: bytes) -> Path:
        with self.file(relpath) as tmp:
            tmp.write_bytes(data)
        return self.out / relpath

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def prediction_arrays(pred: Prediction, *, vertices: bool = False) -> dict[str, np.ndarray]:
    """The ``predictions.npz`` arrays of ``pred`` (see :data:`NPZ_KEYS`)."""
    T = len(pred)
    prior = pred.prior
    arrays = {
        "frame_ids": np.array(pred.frame_ids),
        "gender": np.array(pred.gender),
        "K": pred.K,
        "image_size": np.array(pred.image_size, dtype=np.int64),
        "global_orient": np_matrix_to_axis_angle(pred.global_orient),
        "body_pose": np_matrix_to_axis_angle(pred.body_pose).reshape(T, -1),
        "betas": pred.betas,
        "transl": pred.transl,
        "obj_R": pred.obj_R,
        "obj_T": pred.obj_T,
        "init_obj_R": pred.init_obj_R,
        "init_obj_T": pred.init_obj_T,
        "prior_global_orient": np_matrix_to_axis_angle(prior["global_orient"]),
        "prior_body_pose": np_matrix_to_axis_angle(prior["body_pose"]).reshape(T, -1),
        "prior_betas": prior["betas"],
        "prior_transl": prior["transl"],
        "obj_template_verts": pred.template.verts,
        "obj_template_faces": pred.template.faces,
        "obj_template_offset": pred.template.offset,
        "human_token_indices": pred.token_indices,
    }
    if pred.contact is not None:
        arrays["contact"] = pred.contact
    if vertices:
        arrays.update(vertices=pred.vertices, joints=pred.joints, obj_vertices=pred.obj_vertices)
    return arrays


def write_predictions(staging: Staging, pred: Prediction, *, vertices: bool, meta: dict[str, Any]) -> None:
    """``predictions.npz`` and ``predictions.json`` (the keys' shapes and meanings, ``meta``)."""
    arrays = prediction_arrays(pred, vertices=vertices)
    with staging.file("predictions.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    description = {
        "sequence": pred.name,
        "category": pred.category,
        "gender": pred.gender,
        "frames": len(pred),
        "conventions": CONVENTIONS,
        **meta,
        "keys": {
            k: {"shape": list(v.shape), "dtype": str(v.dtype), "layout": NPZ_KEYS[k][0], "meaning": NPZ_KEYS[k][1]}
            for k, v in arrays.items()
        },
    }
    staging.write_bytes("predictions.json", (json.dumps(description, indent=2) + "\n").encode())


def write_meshes(staging: Staging, pred: Prediction, fmt: str, *, progress: bool = True) -> None:
    """Per-frame human and object meshes ``meshes/<index>_{human,object}.<fmt>`` (ply or glb)."""
    import trimesh
    from tqdm import tqdm

    if fmt not in ("ply", "glb"):
        raise ValueError(f"mesh format must be ply or glb, got {fmt!r}")
    for t in tqdm(range(len(pred)), unit="frame", desc="meshes", disable=not progress):
        for what, verts, faces in (
            ("human", pred.vertices[t], pred.human_faces),
            ("object", pred.obj_vertices[t], pred.template.faces),
        ):
            mesh = trimesh.Trimesh(verts, faces, process=False)
            staging.write_bytes(f"meshes/{t:06d}_{what}.{fmt}", mesh.export(file_type=fmt))
