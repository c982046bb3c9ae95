"""Errors between corresponding vertices: V2V and the acceleration error (paper Sec. 4.1).

- V2V: mean L2 distance between corresponding vertices (the paper reports it on the object,
  whose predicted and ground-truth meshes share the template).
- Acceleration error (Acc_h, Acc_o; as in VisTracker): the acceleration of a vertex at frame t is
  the second finite difference ``x[t-1] - 2 x[t] + x[t+1]`` (units per frame^2, no fps scaling),
  and the error is the mean over vertices of ``|a_gt - a_pred|``, defined for frames 1..T-2.
"""

from __future__ import annotations

import torch


def _check_pair(pred: torch.Tensor, gt: torch.Tensor, what: str) -> None:
    if pred.shape != gt.shape or pred.ndim < 2 or pred.shape[-1] != 3:
        raise ValueError(
            f"{what}: prediction and ground truth must both be [..., V, 3] with the same shape, got "
            f"{tuple(pred.shape)} and {tuple(gt.shape)}"
        )


def v2v_error(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Mean vertex-to-vertex L2 distance: ``pred, gt [..., V, 3]`` -> ``[...]``."""
    _check_pair(pred, gt, "v2v_error")
    return torch.linalg.vector_norm(pred - gt, dim=-1).mean(dim=-1)


def second_difference(x: torch.Tensor) -> torch.Tensor:
    """Acceleration by central second difference along time: ``[T, ...]`` -> ``[T - 2, ...]``."""
    return x[:-2] - 2.0 * x[1:-1] + x[2:]


def acceleration_error(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Per-frame acceleration error: ``pred, gt [T, V, 3]`` -> ``[T - 2]`` (frames 1..T-2).

    Each value is the mean over vertices of ``|a_gt - a_pred|``; empty when ``T < 3``.
    """
    _check_pair(pred, gt, "acceleration_error")
    if pred.ndim != 3:
        raise ValueError(f"acceleration_error expects [T, V, 3] sequences, got shape {tuple(pred.shape)}")
    return torch.linalg.vector_norm(second_difference(gt) - second_difference(pred), dim=-1).mean(dim=-1)
