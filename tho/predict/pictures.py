"""The pictures of a prediction: overlay video, side view, contact heatmap, trajectory plots.

- ``overlay.mp4``: the predicted human and object meshes over the input frames (input camera);
- ``side_view.mp4``: the same 4D result from a virtual camera turned about the vertical axis
  through the scene centre (:mod:`tho.vis.cameras`), where depth errors show;
- ``contact_heatmap.png``: SCAT's HI cross-attention on the human mesh for a few frames (paper
  Fig. 5; needs a spatial block with cross-attention);
- ``trajectories.png``: pelvis and object translation over time, prediction vs prior (and GT).
"""

from __future__ import annotations

from typing import Optional

import cv2
import numpy as np

from tho.geometry import crop_intrinsics, project
from tho.vis.cameras import side_camera
from tho.vis.contact import contact_figure, heat_colors, spread_matrix, vertex_heat
from tho.vis.render import HUMAN_COLOR, OBJECT_COLOR, Mesh, render_meshes
from tho.vis.trajectory import trajectory_figure
from tho.vis.video import VideoWriter, even_size

from .pipeline import Prediction
from .writers import Staging

NECK = 12  # SMPL-family joint index; pelvis -> neck gives the body's up direction
OVERLAY_ALPHA = 0.8
HEATMAP_OBJECT_COLOR = (0.72, 0.72, 0.72)
HEATMAP_BACKGROUND = (255, 255, 255)
HEATMAP_TILE = 320  # pixels
SIDE_SAMPLES = 24  # frames whose vertices frame the side camera


def video_size(pred: Prediction, max_width: int) -> tuple[int, int]:
    """The videos' size: the frames' size, scaled down to at most ``max_width``, made even."""
    W, H = pred.image_size
    s = min(1.0, max_width / W) if max_width > 0 else 1.0
    return even_size(int(round(W * s)), int(round(H * s)))


def read_rgb(path: str) -> np.ndarray:
    bgr = cv2.imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"cannot read frame {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def overlay_frame(pred: Prediction, t: int) -> np.ndarray:
    """Frame ``t`` with the predicted meshes over it, full size ``[H, W, 3]`` uint8."""
    W, H = pred.image_size
    meshes = [
        Mesh(pred.vertices[t], pred.human_faces, HUMAN_COLOR),
        Mesh(pred.obj_vertices[t], pred.template.faces, OBJECT_COLOR),
    ]
    return render_meshes(meshes, pred.K, W, H, background=read_rgb(pred.image_paths[t]), alpha=OVERLAY_ALPHA)


def write_overlay_video(staging: Staging, pred: Prediction, *, fps: float, max_width: int, progress: bool = True) -> None:
    from tqdm import tqdm

    size = video_size(pred, max_width)
    with staging.file("overlay.mp4") as tmp, VideoWriter(tmp, fps) as video:
        for t in tqdm(range(len(pred)), unit="frame", desc="overlay video", disable=not progress):
            video.write(cv2.resize(overlay_frame(pred, t), size, interpolation=cv2.INTER_AREA))


def body_up(joints: np.ndarray) -> Optional[np.ndarray]:
    """The mean pelvis -> neck direction ``[3]`` of ``joints [T, J, 3]`` (None without a neck)."""
    if joints.shape[1] <= NECK:
        return None
    up = (joints[:, NECK] - joints[:, 0]).mean(0)
    norm = np.linalg.norm(up)
    return up / norm if norm > 1e-6 else None


def write_side_view_video(
    staging: Staging, pred: Prediction, *, fps: float, max_width: int, angle_deg: float = 90.0, progress: bool = True
) -> None:
    from tqdm import tqdm

    width, height = video_size(pred, max_width)
    frames = np.unique(np.linspace(0, len(pred) - 1, min(SIDE_SAMPLES, len(pred))).round().astype(int))
    points = np.concatenate([pred.vertices[frames, ::8].reshape(-1, 3), pred.obj_vertices[frames].reshape(-1, 3)])
    camera = side_camera(points, width, height, angle_deg=angle_deg, up=body_up(pred.joints))
    with staging.file("side_view.mp4") as tmp, VideoWriter(tmp, fps) as video:
        for t in tqdm(range(len(pred)), unit="frame", desc="side view", disable=not progress):
            meshes = [
                Mesh(camera.to_camera(pred.vertices[t]), pred.human_faces, HUMAN_COLOR),
                Mesh(camera.to_camera(pred.obj_vertices[t]), pred.template.faces, OBJECT_COLOR),
            ]
            video.write(render_meshes(meshes, camera.K, width, height))


def heatmap_tile(pred: Prediction, t: int, heat: np.ndarray, *, size: int = HEATMAP_TILE, margin: float = 0.1) -> np.ndarray:
    """The human mesh of frame ``t`` coloured by ``heat [V]`` (the object in grey), seen by the
    input camera through a square crop around both meshes, rendered at ``size x size``."""
    pix = project(pred.K, np.concatenate([pred.vertices[t], pred.obj_vertices[t]]))
    lo, hi = pix.min(0), pix.max(0)
    box = np.array([*(lo + hi) / 2, (hi - lo).max() * (1 + 2 * margin) + 1.0], dtype=np.float32)
    meshes = [
        Mesh(pred.vertices[t], pred.human_faces, heat_colors(heat)),
        Mesh(pred.obj_vertices[t], pred.template.faces, HEATMAP_OBJECT_COLOR),
    ]
    canvas = np.full((size, size, 3), HEATMAP_BACKGROUND, np.uint8)
    return render_meshes(meshes, crop_intrinsics(pred.K, box, size), size, size, background=canvas)


def write_contact_heatmap(staging: Staging, pred: Prediction, template: np.ndarray, *, tiles: int = 4) -> bool:
    """``contact_heatmap.png`` for ``tiles`` frames spread over the sequence; ``template [V, 3]``
    is the body model's rest mesh (where the attention is spread from the token vertices).
    Returns False (and writes nothing) when the prediction has no HI attention."""
    if pred.contact is None:
        return False
    spread = spread_matrix(template, pred.token_indices)
    frames = np.unique(np.linspace(0, len(pred) - 1, min(tiles, len(pred))).round().astype(int))
    heat = vertex_heat(pred.contact[frames], spread)
    images = [heatmap_tile(pred, t, h) for t, h in zip(frames, heat)]
    staging.write_bytes("contact_heatmap.png", contact_figure(images, [f"frame {pred.frame_ids[t]}" for t in frames]))
    return True


def write_trajectories(staging: Staging, pred: Prediction) -> None:
    png = trajectory_figure(
        np.arange(len(pred)),
        pelvis={"prediction": pred.joints[:, 0], "prior": pred.prior["pelvis"], "ground truth": pred.gt_pelvis},
        obj={"prediction": pred.obj_T, "initialisation": pred.init_obj_T, "ground truth": pred.gt_obj_T},
        title=f"{pred.name} ({pred.category})",
    )
    staging.write_bytes("trajectories.png", png)
