"""Multi-layer perceptron: the one MLP shape used across THO.

Every "MLP" of the paper (the vertex-encoder projections of Sec. 3.2 and the supplementary, the
object initialiser, MLP_O / MLP_J / MLP_G of the global motion tokenisation of Sec. 3.4, the
parameter heads) and every transformer "FFN" (an MLP with a 4x hidden width) is this module:
``Linear -> GELU -> (Dropout) -> ... -> Linear``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class MLP(nn.Module):
    """``layers`` linear layers with GELU between them. ``[..., in_dim] -> [..., out_dim]``.

    ``zero_init_last`` zeroes the weight and bias of the last layer, so that the module outputs
    exactly 0 until it is trained: MLP_G (supplementary, "strictly zero-initialized") and the
    parameter heads, which predict corrections that must start at zero.
    """

    def __init__(
        self,
        in_dim: int,
        hidden_dim: int,
        out_dim: int,
        *,
        layers: int = 2,
        dropout: float = 0.0,
        zero_init_last: bool = False,
    ):
        super().__init__()
        if layers < 1:
            raise ValueError(f"an MLP needs at least one layer, got layers={layers}")
        dims = [in_dim] + [hidden_dim] * (layers - 1) + [out_dim]
        mods: list[nn.Module] = []
        for i in range(layers):
            mods.append(nn.Linear(dims[i], dims[i + 1]))
            if i < layers - 1:
                mods.append(nn.GELU())
                if dropout > 0:
                    mods.append(nn.Dropout(dropout))
        self.net = nn.Sequential(*mods)
        if zero_init_last:
            last = self.net[-1]
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)

    @property
    def last(self) -> nn.Linear:
        return self.net[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def forward_concat(self, x: torch.Tensor, extra: torch.Tensor) -> torch.Tensor:
        """``self(cat([x, extra], -1))`` for ``x [..., C]``, ``extra [..., E]`` without writing the
        concatenation: the first layer applies its two column blocks, ``W_x x + W_e extra + b``,
        in one GEMM accumulating onto the ``extra`` term (the vertex encoder's ``[P, C + 3]``
        inputs, with ``C = 1024``, would otherwise be copied once more per point)."""
        first = self.net[0]
        C = x.shape[-1]
        lead = x.shape[:-1]
        x2, e2 = x.reshape(-1, C), extra.reshape(-1, extra.shape[-1]).to(x.dtype)
        out = torch.addmm(F.linear(e2, first.weight[:, C:], first.bias), x2, first.weight[:, :C].t())
        return self.net[1:](out.view(*lead, -1))
