"""Dense per-cell targets for pretraining a stand-in backbone on the synthetic world.

THO's backbone is a frozen, pretrained DINOv3 (paper Sec. 4.2). Where DINOv3 cannot be used (no
weights, a CPU), a small stand-in ViT is pretrained once on the world's training split and then
frozen, so that THO trains on fixed, informative features as in the paper. The pretext task is
dense correspondence (DensePose / NOCS style), rendered from the ground truth into each crop:

========  ==  ===========================================================================
channel    n  per feature cell of the crop (cells of ``stride x stride`` pixels)
========  ==  ===========================================================================
human      1  fraction of the cell's pixels on the visible human surface
object     1  fraction on the visible object surface
body_xyz   3  mean rest-pose (T-pose template) position of the visible human surface, m
obj_xyz    3  mean canonical template position of the visible object surface / radius
offset     3  mean camera-frame position of the visible surface minus the pelvis', m
========  ==  ===========================================================================

The ``*_xyz`` / ``offset`` means are taken over the covered pixels only; their weights
(``[N, 3, h, w]``: human, object and foreground coverage) say how much each cell counts. None of
this uses the masks THO gets as input beyond what the renderer already knows, and nothing of the
test split: :mod:`tho.pretrain.train` reads the training split only.

Rendering is :mod:`tho.vis.raster` (numpy z-buffer, the world's own renderer): one depth test for
human and object together, so occlusion between them is exact.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tho.vis.raster import concat_meshes, interpolate, rasterize

CHANNELS = ("human", "object", "body_x", "body_y", "body_z", "obj_x", "obj_y", "obj_z", "dx", "dy", "dz")
NUM_CHANNELS = len(CHANNELS)


class DenseTargets(NamedTuple):
    values: np.ndarray  # [C = 11, h, w] float32 (CHANNELS)
    weights: np.ndarray  # [3, h, w] float32 coverage: human, object, foreground


def _cell_sum(x: np.ndarray, stride: int) -> np.ndarray:
    """``x [S, S, C]`` -> per-cell sums ``[C, S / stride, S / stride]``."""
    S = x.shape[0]
    h = S // stride
    return x[: h * stride, : h * stride].reshape(h, stride, h, stride, -1).sum(axis=(1, 3)).transpose(2, 0, 1)


def dense_targets(
    verts_h: np.ndarray,
    faces_h: np.ndarray,
    rest_h: np.ndarray,
    verts_o: np.ndarray,
    faces_o: np.ndarray,
    canon_o: np.ndarray,
    pelvis: np.ndarray,
    K_crop: np.ndarray,
    size: int,
    stride: int,
) -> DenseTargets:
    """One crop's targets. ``verts_h [V, 3]`` / ``verts_o [Vo, 3]``: posed meshes in the camera
    frame; ``rest_h [V, 3]``: the body's rest-pose positions; ``canon_o [Vo, 3]``: the template
    positions scaled to unit radius; ``pelvis [3]``: the pelvis joint (camera frame); ``K_crop [3, 3]``; ``size``: crop side; ``stride``: pixels
    per feature cell."""
    verts, faces, mesh_id = concat_meshes([(verts_h, faces_h), (verts_o, faces_o)])
    frags = rasterize(verts, faces, K_crop, size, size)
    fg = frags.face_index >= 0
    which = np.full(fg.shape, -1, dtype=np.int32)
    which[fg] = mesh_id[frags.face_index[fg]]
    human = (which == 0).astype(np.float32)[..., None]
    obj = (which == 1).astype(np.float32)[..., None]
    fgf = fg.astype(np.float32)[..., None]
    attr = np.concatenate([np.concatenate([rest_h, canon_o]), verts - np.asarray(pelvis)[None]], axis=1)
    xyz, offset = np.split(interpolate(frags, faces, attr.astype(np.float32)), 2, axis=-1)  # [S, S, 3] each
    sums = _cell_sum(np.concatenate([human, obj, fgf, xyz * human, xyz * obj, offset * fgf], axis=-1), stride)
    area = float(stride * stride)
    cover = sums[:3] / area  # human, object, foreground fractions
    safe = np.maximum(sums[:3], 1e-6)
    values = np.concatenate([cover[:2], sums[3:6] / safe[0:1], sums[6:9] / safe[1:2], sums[9:12] / safe[2:3]])
    return DenseTargets(values.astype(np.float32), cover.astype(np.float32))
