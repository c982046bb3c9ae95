"""Alignment protocols: how a predicted sequence is brought onto the ground truth before scoring.

All three fit a similarity transform (:func:`~tho.metrics.procrustes.similarity_procrustes`) on the
combined human + object vertices and differ in how many frames share one transform:

- ``first_frame`` (THO, paper Sec. 4.1, after CARI4D; the default): one transform fitted on
  frame 0 and applied to the whole sequence, so drift, global trajectory errors and jitter all
  stay visible.
- ``window`` (VisTracker): one transform per window of ``window`` frames (300 = 10 s at 30 fps),
  fitted on all vertices of all frames of that window. Windows are ``[0, W), [W, 2W), ...``; the
  last one may be shorter.
- ``per_frame`` (CHORE, a single-image method): one transform per frame.

Acceleration (:func:`acceleration_segments`) is measured only across frames that share a
transform: per window for ``window`` (VisTracker computes it window by window, so the jump
between two windows' transforms is not an acceleration), the whole sequence otherwise.
"""

from __future__ import annotations

from typing import Literal, get_args

import torch

from .procrustes import SimilarityTransform, similarity_procrustes

Protocol = Literal["first_frame", "window", "per_frame"]
PROTOCOLS: tuple[str, ...] = get_args(Protocol)


def check_protocol(protocol: str, window: int) -> None:
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown alignment protocol {protocol!r}; choose one of {', '.join(PROTOCOLS)}")
    if window < 1:
        raise ValueError(f"alignment window must be >= 1 frame, got {window}")


def alignment_windows(num_frames: int, protocol: Protocol, window: int = 300) -> list[tuple[int, int]]:
    """Frame ranges ``[start, stop)`` that share one similarity transform."""
    check_protocol(protocol, window)
    if protocol == "first_frame":
        return [(0, num_frames)]
    step = 1 if protocol == "per_frame" else window
    return [(s, min(s + step, num_frames)) for s in range(0, num_frames, step)]


def acceleration_segments(num_frames: int, protocol: Protocol, window: int = 300) -> list[tuple[int, int]]:
    """Frame ranges ``[start, stop)`` within which the acceleration error is measured."""
    check_protocol(protocol, window)
    if protocol == "window":
        return alignment_windows(num_frames, protocol, window)
    return [(0, num_frames)]


def fit_alignment(pred: torch.Tensor, gt: torch.Tensor, protocol: Protocol, window: int = 300) -> SimilarityTransform:
    """Per-frame similarity transforms ``[T]`` (R ``[T, 3, 3]``, t ``[T, 3]``, s ``[T]``) taking the
    prediction onto the ground truth; ``pred, gt [T, V, 3]`` are the combined human + object vertices.
    """
    T = pred.shape[0]
    if protocol == "per_frame":
        check_protocol(protocol, window)
        return similarity_procrustes(pred, gt)
    transforms = []
    for start, stop in alignment_windows(T, protocol, window):
        fit_on = slice(0, 1) if protocol == "first_frame" else slice(start, stop)
        tr = similarity_procrustes(pred[fit_on].reshape(-1, 3), gt[fit_on].reshape(-1, 3))
        transforms.append(SimilarityTransform(*(x.expand(stop - start, *x.shape) for x in tr)))
    return SimilarityTransform(*(torch.cat(parts) for parts in zip(*transforms)))


def align_sequence(
    pred_h: torch.Tensor,
    pred_o: torch.Tensor,
    gt_h: torch.Tensor,
    gt_o: torch.Tensor,
    protocol: Protocol = "first_frame",
    window: int = 300,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Align a predicted HOI sequence to the ground truth under ``protocol``.

    ``pred_h, gt_h [T, V_h, 3]``, ``pred_o, gt_o [T, V_o, 3]`` -> aligned ``(pred_h [T, V_h, 3],
    pred_o [T, V_o, 3])`` in float64. The transform is fitted on both meshes together.
    """
    transform = fit_alignment(torch.cat([pred_h, pred_o], dim=1), torch.cat([gt_h, gt_o], dim=1), protocol, window)
    return transform.apply(pred_h.double()), transform.apply(pred_o.double())
