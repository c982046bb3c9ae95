"""Rotary positional embedding over one axis (Su et al., RoFormer), as TIAT uses it over time.

Paper Sec. 3.4: queries and keys of frame ``t`` are rotated by ``R^p_t``; because rotations
compose, ``<R_t q, R_s k> = <q, R_{s-t} k>``, so attention scores depend on ``s - t`` only and
the temporal transformer is translation invariant in time. Channel pairs ``(i, i + d/2)`` rotate
at frequency ``theta^(-2i/d)`` (the "rotate half" layout).
"""

from __future__ import annotations

import torch
from torch import nn


class RotaryEmbedding(nn.Module):
    """cos/sin tables for positions. ``forward(positions [T]) -> (cos, sin)``, each ``[T, head_dim]``."""

    inv_freq: torch.Tensor

    def __init__(self, head_dim: int, theta: float = 10000.0):
        super().__init__()
        if head_dim % 2:
            raise ValueError(f"rotary embedding needs an even head dimension, got {head_dim}")
        inv_freq = theta ** (-torch.arange(0, head_dim, 2, dtype=torch.float64) / head_dim)
        self.register_buffer("inv_freq", inv_freq.float(), persistent=False)

    def forward(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # float64: in float32, t * f is off by up to ulp(t f) / 2 (5e-4 rad at t = 14300), so scores
        # would drift with absolute time; relative time only is then exact to float32 rounding
        angles = positions.double()[:, None] * self.inv_freq.double()[None, :]  # [T, head_dim / 2]
        angles = torch.cat([angles, angles], dim=-1)  # [T, head_dim]
        return angles.cos().float(), angles.sin().float()


def rotate_half(x: torch.Tensor) -> torch.Tensor:
    x1, x2 = x.chunk(2, dim=-1)
    return torch.cat([-x2, x1], dim=-1)


def apply_rotary(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate ``x [..., T, head_dim]`` by the tables of :class:`RotaryEmbedding` (``[T, head_dim]``)."""
    return x * cos.to(x.dtype) + rotate_half(x) * sin.to(x.dtype)
