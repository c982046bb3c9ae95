"""Exact Chamfer distance between point sets (paper Sec. 4.1, CD_h / CD_o / CD_c).

The field's definition (CHORE, VisTracker, CARI4D): the mean nearest-neighbour L2 distance
(not squared) from prediction to ground truth plus the mean from ground truth to prediction,
summed, not halved. Both backends are exact, no approximation:

- ``"kdtree"`` (the CPU default): pykdtree's kd-tree (:func:`kdtree`; scipy's ``cKDTree`` where
  pykdtree is not installed), one tree per point set, the frames of a batch spread over
  ``torch.get_num_threads()`` threads (the queries release the GIL). For 10,000 points in 3-D
  its exact queries take about 0.6x the time of ``cKDTree``'s (leaves of 32 points, float64
  throughout, the same distances to the last bit on the benchmark's samples); ``tho bench eval``
  times the whole evaluation against a plain cKDTree pipeline.
- ``"cdist"`` (the CUDA default): brute force with ``torch.cdist`` in float64 and the direct
  difference formula (the ``|x|^2 + |y|^2 - 2xy`` shortcut cancels badly for points a few metres
  from the camera), in row chunks of at most 2**26 distances; one pass gives both directions.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from typing import Literal

import numpy as np
import torch

Backend = Literal["auto", "kdtree", "cdist"]
BACKENDS: tuple[str, ...] = ("auto", "kdtree", "cdist")

# distances held at once by the cdist backend (float64): 2**26 = 512 MB
_CDIST_BUDGET = 2**26


def _check(x: torch.Tensor, y: torch.Tensor) -> None:
    if x.ndim < 2 or x.shape[-1] != 3 or y.ndim < 2 or y.shape[-1] != 3:
        raise ValueError(f"point sets must be [..., N, 3] and [..., M, 3], got {tuple(x.shape)} and {tuple(y.shape)}")
    if x.shape[:-2] != y.shape[:-2]:
        raise ValueError(f"batch dimensions differ: {tuple(x.shape[:-2])} vs {tuple(y.shape[:-2])}")
    if x.shape[-2] == 0 or y.shape[-2] == 0:
        raise ValueError("Chamfer distance of an empty point set is undefined")


# leaf size of the kd-trees: 32 queried fastest on 10,000 body samples (16: 1.1x, 64: 1.15x the time)
LEAF_SIZE = 32


@functools.cache
def kdtree_library() -> str:
    """``"pykdtree"``, or ``"scipy"`` where pykdtree is not installed (the same exact distances,
    slower queries). pykdtree parallelises each query with its own OpenMP runtime; the callers
    here parallelise over frames instead (a query of 10,000 points is too short to split well),
    so that runtime is held at one thread. Only pykdtree's private libgomp is touched, not torch's."""
    try:
        import pykdtree.kdtree  # noqa: F401
    except ImportError:
        return "scipy"
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return "pykdtree"
    controller = ThreadpoolController()
    own = [lib.filepath for lib in controller.lib_controllers if "pykdtree" in lib.filepath]
    if own:  # wheels without OpenMP (macOS) bring none
        controller.select(filepath=own).limit(limits=1)
    return "pykdtree"


def kdtree(points: np.ndarray):
    """An exact kd-tree over ``points [N, 3]`` for :func:`nn_distances` (float64)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if kdtree_library() == "pykdtree":
        from pykdtree.kdtree import KDTree

        return KDTree(points, leafsize=LEAF_SIZE)
    from scipy.spatial import cKDTree

    return cKDTree(points, leafsize=LEAF_SIZE, balanced_tree=False, compact_nodes=False)


def nn_distances(tree, queries: np.ndarray, bound: float | None = None) -> np.ndarray:
    """Nearest-neighbour distances ``[M]`` (float64) of ``queries [M, 3]`` in a :func:`kdtree`;
    with ``bound``, ``inf`` where no point lies within ``bound`` (a faster, pruned search)."""
    queries = np.ascontiguousarray(queries, dtype=np.float64)
    return tree.query(queries, k=1, distance_upper_bound=np.inf if bound is None else bound)[0]


def _kdtree_pair(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-neighbour distances x -> y ``[N]`` and y -> x ``[M]`` of one frame (float64)."""
    return nn_distances(kdtree(y), x), nn_distances(kdtree(x), y)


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
