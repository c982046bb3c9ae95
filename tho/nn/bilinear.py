"""Bilinear sampling of a feature map at many points, as a weighted gather.

``bilinear_sample(feats, xy)`` equals ``F.grid_sample(feats, grid, mode="bilinear",
padding_mode="zeros", align_corners=False)`` with ``xy`` in cell coordinates (cell ``j`` has
its centre at ``j``), values and gradients (to the features and to the points), but reads the
map as a channels-last table ``[N * h * w, C]``: every point is the ``per_sample_weights`` sum of
its four neighbouring rows (``F.embedding_bag``), so each read is a contiguous run of ``C``
numbers. ``grid_sample`` on a channels-first map strides by ``h * w`` between channels; for the
vertex encoder's 517 points on a 1024-channel map that is about 3x slower in fp32 and 7-11x in
bf16 on one CPU core (``tools/bench_sampler.py``); on a channels-first map the gather pays a
transposing copy first and is no faster than ``grid_sample``. A map whose memory is already channels-last (a ViT's token
sequence viewed as ``[N, C, h, w]``) is read without a copy.

Several point sets can share one gather (``bilinear_sample(feats, xy_a, xy_b)``): each comes
back as its own contiguous ``[N, P_i, C]`` tensor, ready for its own linear layer.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

_CORNERS = ((0, 0), (1, 0), (0, 1), (1, 1))  # (dx, dy) of the four neighbours


def tokens_as_map(tokens: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """A ViT's patch tokens ``[..., h * w, C]`` as a map ``[..., C, h, w]``: a view, with the
    channels innermost in memory (what :func:`bilinear_sample` reads without a copy)."""
    return tokens.transpose(-1, -2).unflatten(-1, size)


def map_as_tokens(feats: torch.Tensor) -> torch.Tensor:
    """``feats [N, C, h, w]`` as rows ``[N, h * w, C]``: a view (no copy for either memory format)."""
    return feats.flatten(2).transpose(1, 2)


def _corners(xy: torch.Tensor, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat cell index ``[N, P, 4]`` (within one map) and bilinear weight ``[N, P, 4]`` of the
    four neighbours of ``xy [N, P, 2]``; neighbours outside the map (and non-finite points)
    weigh 0, as ``grid_sample``'s zero padding."""
    finite = torch.isfinite(xy).all(dim=-1, keepdim=True)
    xy = torch.where(finite, xy, torch.full_like(xy, -2.0))  # off the map: every weight is 0
    x, y = xy.unbind(-1)
    x0, y0 = x.detach().floor(), y.detach().floor()
    fx, fy = x - x0, y - y0  # carry the gradient to the points
    index, weight = [], []
    for dx, dy in _CORNERS:
        cx, cy = x0 + dx, y0 + dy
        inside = (cx >= 0) & (cx <= w - 1) & (cy >= 0) & (cy <= h - 1)
        wx = fx if dx else 1 - fx
        wy = fy if dy else 1 - fy
        weight.append(wx * wy * inside)
        index.append(cy.clamp(0, h - 1) * w + cx.clamp(0, w - 1))
    return torch.stack(index, -1).long(), torch.stack(weight, -1)


def bilinear_sample(feats: torch.Tensor, *xy: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``feats [N, C, h, w]`` (any memory format) at each ``xy [N, P_i, 2]`` (cell coordinates,
    ``x`` along ``w``) -> one ``[N, P_i, C]`` per point set, in ``feats.dtype``."""
    if not xy:
        raise ValueError("bilinear_sample needs at least one point set")
    N, C, h, w = feats.shape
    table = map_as_tokens(feats).reshape(N * h * w, C)  # a view when channels-last
    base = torch.arange(N, device=feats.device).view(N, 1, 1) * (h * w)
    indices, weights, sizes = [], [], []
    for points in xy:
        if points.shape[0] != N or points.shape[-1] != 2:
            raise ValueError(f"points must be [{N}, P, 2], got {tuple(points.shape)}")
        index, weight = _corners(points.float(), h, w)
        indices.append((index + base).reshape(-1, 4))
        weights.append(weight.reshape(-1, 4))
        sizes.append(points.shape[1])
    out = F.embedding_bag(
        torch.cat(indices), table, per_sample_weights=torch.cat(weights).to(table.dtype), mode="sum"
    )  # [N * sum(P_i), C]: point set after point set
    return tuple(part.view(N, p, C) for part, p in zip(out.split([N * p for p in sizes]), sizes))
