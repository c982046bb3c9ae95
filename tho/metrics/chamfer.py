"""Exact Chamfer distance between point sets (paper Sec. 4.1, CD_h / CD_o / CD_c).

The field's definition (CHORE, VisTracker, CARI4D): the mean nearest-neighbour L2 distance
(not squared) from prediction to ground truth plus the mean from ground truth to prediction,
summed, not halved. Both backends are exact, no approximation:

- ``"kdtree"`` (the CPU default): scipy's ``cKDTree``, one tree per point set, the frames of a
  batch spread over ``torch.get_num_threads()`` threads (cKDTree releases the GIL), queries issued
  in the tree's own spatial order for cache locality. Distances are float64, as in the reference
  code; ``tools/bench_chamfer.py`` times it against the plain per-frame cKDTree loop.
- ``"cdist"`` (the CUDA default): brute force with ``torch.cdist`` in float64 and the direct
  difference formula (the ``|x|^2 + |y|^2 - 2xy`` shortcut cancels badly for points a few metres
  from the camera), in row chunks of at most 2**26 distances; one pass gives both directions.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Literal

import numpy as np
import torch
from scipy.spatial import cKDTree

Backend = Literal["auto", "kdtree", "cdist"]

# distances held at once by the cdist backend (float64): 2**26 = 512 MB
_CDIST_BUDGET = 2**26


def _check(x: torch.Tensor, y: torch.Tensor) -> None:
    if x.ndim < 2 or x.shape[-1] != 3 or y.ndim < 2 or y.shape[-1] != 3:
        raise ValueError(f"point sets must be [..., N, 3] and [..., M, 3], got {tuple(x.shape)} and {tuple(y.shape)}")
    if x.shape[:-2] != y.shape[:-2]:
        raise ValueError(f"batch dimensions differ: {tuple(x.shape[:-2])} vs {tuple(y.shape[:-2])}")
    if x.shape[-2] == 0 or y.shape[-2] == 0:
        raise ValueError("Chamfer distance of an empty point set is undefined")


def _kdtree_pair(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-neighbour distances x -> y ``[N]`` and y -> x ``[M]`` of one frame (float64)."""
    # sliding-midpoint trees with larger leaves build faster and query as fast (exactness unchanged)
    tx, ty = (cKDTree(p, leafsize=32, balanced_tree=False, compact_nodes=False) for p in (x, y))
    d_xy = np.empty(len(x))
    d_xy[tx.indices] = ty.query(x[tx.indices])[0]
    d_yx = np.empty(len(y))
    d_yx[ty.indices] = tx.query(y[ty.indices])[0]
    return d_xy, d_yx


def _kdtree(x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    xs = x.detach().to("cpu", torch.float64).reshape(-1, *x.shape[-2:]).numpy()
    ys = y.detach().to("cpu", torch.float64).reshape(-1, *y.shape[-2:]).numpy()
    workers = max(1, min(torch.get_num_threads(), len(xs)))
    if len(xs) == 0:  # an empty batch of frames
        return x.new_empty(x.shape[:-1], dtype=torch.float64), y.new_empty(y.shape[:-1], dtype=torch.float64)
    if workers == 1:
        pairs = [_kdtree_pair(a, b) for a, b in zip(xs, ys)]
    else:
        with ThreadPoolExecutor(workers) as pool:
            pairs = list(pool.map(_kdtree_pair, xs, ys))
    d_xy = torch.from_numpy(np.stack([p[0] for p in pairs])).reshape(x.shape[:-1])
    d_yx = torch.from_numpy(np.stack([p[1] for p in pairs])).reshape(y.shape[:-1])
    return d_xy.to(x.device), d_yx.to(x.device)


def _cdist(x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    xs = x.detach().double().reshape(-1, *x.shape[-2:])
    ys = y.detach().double().reshape(-1, *y.shape[-2:])
    d_xy = torch.empty(xs.shape[:-1], dtype=torch.float64, device=x.device)
    d_yx = torch.full(ys.shape[:-1], float("inf"), dtype=torch.float64, device=x.device)
    rows = max(1, _CDIST_BUDGET // max(1, xs.shape[0] * ys.shape[1]))
    for start in range(0, xs.shape[1], rows):
        block = torch.cdist(xs[:, start : start + rows], ys, compute_mode="donot_use_mm_for_euclid_dist")
        d_xy[:, start : start + rows] = block.amin(dim=2)
        d_yx = torch.minimum(d_yx, block.amin(dim=1))
    return d_xy.reshape(x.shape[:-1]), d_yx.reshape(y.shape[:-1])


def nearest_neighbor_distances(
    x: torch.Tensor, y: torch.Tensor, backend: Backend = "auto"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact nearest-neighbour L2 distances both ways: ``x [..., N, 3]``, ``y [..., M, 3]`` ->
    ``(d_xy [..., N], d_yx [..., M])`` float64, where ``d_xy[i] = min_j |x_i - y_j|``.

    ``backend="auto"`` uses the KD-tree on the CPU and brute force on a GPU.
    """
    _check(x, y)
    if backend == "auto":
        backend = "cdist" if x.is_cuda else "kdtree"
    if backend == "kdtree":
        return _kdtree(x, y)
    if backend == "cdist":
        return _cdist(x, y)
    raise ValueError(f"unknown Chamfer backend {backend!r}; use 'auto', 'kdtree' or 'cdist'")


def chamfer_distance(x: torch.Tensor, y: torch.Tensor, backend: Backend = "auto") -> torch.Tensor:
    """Bidirectional Chamfer distance ``mean_i min_j |x_i - y_j| + mean_j min_i |x_i - y_j|``.

    ``x [..., N, 3]``, ``y [..., M, 3]`` -> ``[...]`` float64, in the units of the input.
    """
    d_xy, d_yx = nearest_neighbor_distances(x, y, backend)
    return d_xy.mean(dim=-1) + d_yx.mean(dim=-1)
