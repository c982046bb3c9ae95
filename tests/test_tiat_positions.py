"""Where TIAT's positions come from (paper Sec. 3.4; supplementary "TIAT"; Table 3 "w/o RoPE").

    f~_t = sum_s Softmax_s((R_t W^q f_t)^T (R_s W^k f_s) + m_ts) W^v f_s,   m_ts = 0 iff |t - s| < L

A transformer without positions is permutation-equivariant over time (and, with the symmetric
band mask, equivariant to reversing time). TIAT must not be: the only positions are the rotary
operators R_t on queries and keys. These tests pin that from several sides:

- the whole block against a transcription of the formula above (own RoPE, own band, own layers);
- order sensitivity: reversing or shuffling the frames changes the outputs, while the same
  weights with the rotations switched off are exactly equivariant (so the test can tell);
- values are never rotated: a constant sequence stays constant (no absolute position anywhere),
  whereas the "w/o RoPE" ablation (APE, recipes/ablations/wo_rope.yaml) does not;
- RoPE on versus off differ, and APE's only position is its additive embedding.

The existing tests/test_temporal.py covers the chunked band against a dense mask, translation
invariance with the band, the receptive field and padding.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from tho import registry
from tho.config import load_recipe
from tho_plugins.temporal.ape_sliding import APESlidingTransformer
from tho_plugins.temporal.rope_local import RopeLocalTIAT

RECIPES = Path(__file__).resolve().parent.parent / "recipes"
DIM, HEADS, LAYERS, WINDOW = 32, 4, 2, 4
SMALL = {"layers": LAYERS, "heads": HEADS, "window": WINDOW}


def _node(recipe: str) -> dict:
    """The recipe's temporal node at test size (same plugin, same other options)."""
    node = OmegaConf.to_container(load_recipe(RECIPES / recipe).model.temporal, resolve=True)
    return {**node, **SMALL}


def _tiat() -> RopeLocalTIAT:
    torch.manual_seed(0)
    m = registry.build("temporal", _node("full.yaml"), dim=DIM).double().eval()
    assert isinstance(m, RopeLocalTIAT)
    return m


def _ape() -> APESlidingTransformer:
    torch.manual_seed(0)
    node = {**_node("ablations/wo_rope.yaml"), "window": 8}
    m = registry.build("temporal", node, dim=DIM).double().eval()
    assert isinstance(m, APESlidingTransformer)
    return m


class _NoRotation(torch.nn.Module):
    """cos = 1, sin = 0 at every position: the same block with the rotations switched off."""

    def __init__(self, head_dim: int):
        super().__init__()
        self.head_dim = head_dim

    def forward(self, positions):
        T = positions.shape[0]
        return torch.ones(T, self.head_dim), torch.zeros(T, self.head_dim)


def _position_free(tiat: RopeLocalTIAT) -> RopeLocalTIAT:
    import copy

    free = copy.deepcopy(tiat)
    free.rope = _NoRotation(DIM // HEADS)
    return free


# --------------------------------------------------------------------------- the transcription
def _rotate(x: torch.Tensor, pos: torch.Tensor, theta: float = 10000.0) -> torch.Tensor:
    """R^p_t of RoFormer on ``x [..., T, d]``: channel pair (i, i + d/2) turns by t * theta^(-2i/d)
    (the pairing of tho/nn/rope.py; another pairing would not load the same checkpoints)."""
    d = x.shape[-1]
    freq = theta ** (-torch.arange(0, d // 2, dtype=torch.float64) * 2 / d)
    ang = pos.double()[:, None] * freq[None]  # [T, d/2]
    c, s = ang.cos(), ang.sin()
    a, b = x[..., : d // 2], x[..., d // 2 :]
    return torch.cat([a * c - b * s, a * s + b * c], dim=-1)


def _attention(layer, h: torch.Tensor, window: int) -> torch.Tensor:
    a = layer.attn
    B, T, _ = h.shape
    d = DIM // HEADS

    def heads(x):
        return x.view(B, T, HEADS, d).transpose(1, 2)  # [B, H, T, d]

    q = heads(h @ a.q_proj.weight.T + a.q_proj.bias)
    k = heads(h @ a.k_proj.weight.T)  # no key bias in tho.nn.MultiHeadAttention
    v = heads(h @ a.v_proj.weight.T + a.v_proj.bias)
    pos = torch.arange(T)
    q, k = _rotate(q, pos), _rotate(k, pos)  # queries and keys rotated, values not
    t = pos[:, None]
    s = pos[None, :]
    m = torch.where((t - s).abs() < window, 0.0, float("-inf")).double()  # the band |t - s| < L
    A = torch.softmax(q @ k.transpose(-1, -2) / d**0.5 + m, dim=-1)
    out = (A @ v).transpose(1, 2).reshape(B, T, DIM)
    return out @ a.out_proj.weight.T + a.out_proj.bias


def _ffn(layer, x):
    l1, l2 = layer.ffn.net[0], layer.ffn.net[-1]
    return F.gelu(x @ l1.weight.T + l1.bias) @ l2.weight.T + l2.bias


def reference_tiat(tiat: RopeLocalTIAT, x: torch.Tensor) -> torch.Tensor:
    """Pre-LN layers (``norm_first``, the recipe's default) and the final LayerNorm."""
    for layer in tiat.layers:
        assert layer.norm_first
        ln = lambda y, n: F.layer_norm(y, (DIM,), n.weight, n.bias, n.eps)  # noqa: E731
        x = x + _attention(layer, ln(x, layer.norm1), tiat.window)
        x = x + _ffn(layer, ln(x, layer.norm2))
    n = tiat.final_norm
    return F.layer_norm(x, (DIM,), n.weight, n.bias, n.eps)


@pytest.mark.parametrize("T", [3, 11])  # inside one window, and longer than the band (chunked)
def test_tiat_equals_the_transcribed_formula(T):
    tiat = _tiat()
    x = torch.randn(2, T, DIM, generator=torch.Generator().manual_seed(T), dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(tiat(x), reference_tiat(tiat, x), rtol=1e-5, atol=1e-5)


# --------------------------------------------------------------------------- order sensitivity
def _x(T: int, seed: int = 1) -> torch.Tensor:
    return torch.randn(1, T, DIM, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


@torch.no_grad()
def test_reversing_time_changes_tiat_but_not_a_position_free_block():
    """The band is symmetric in t - s, so only positions can break reversal-equivariance."""
    tiat = _tiat()
    free = _position_free(tiat)
    x = _x(13)
    torch.testing.assert_close(free(x.flip(1)).flip(1), free(x), rtol=1e-9, atol=1e-9)
    diff = (tiat(x.flip(1)).flip(1) - tiat(x)).abs().amax()
    assert diff > 1e-2, f"TIAT is blind to the direction of time (max change {diff:.2e})"


@torch.no_grad()
def test_shuffling_frames_changes_tiat_but_not_a_position_free_block():
    """Within one window (T <= L) a position-free block is permutation-equivariant."""
    tiat = _tiat()
    free = _position_free(tiat)
    x = _x(WINDOW)
    perm = torch.tensor([2, 0, 3, 1])
    torch.testing.assert_close(free(x[:, perm]), free(x)[:, perm], rtol=1e-9, atol=1e-9)
    diff = (tiat(x[:, perm]) - tiat(x)[:, perm]).abs().amax()
    assert diff > 1e-2, f"TIAT is blind to the order of frames (max change {diff:.2e})"


@torch.no_grad()
def test_rope_on_and_off_differ():
    tiat = _tiat()
    x = _x(9)
    assert (tiat(x) - _position_free(tiat)(x)).abs().amax() > 1e-2


# --------------------------------------------------------------------------- relative vs absolute
@torch.no_grad()
def test_rope_keeps_a_constant_sequence_constant_and_ape_does_not():
    """RoPE rotates queries and keys only: on a constant sequence every attention output is the
    one value vector, whatever the weights, so every frame gets the same output (no absolute
    position). APE adds a learned embedding per position: the frames differ."""
    x = _x(1).expand(1, 6, DIM).contiguous()
    y = _tiat()(x)
    torch.testing.assert_close(y, y[:, :1].expand_as(y), rtol=1e-9, atol=1e-9)
    z = _ape()(x)
    assert (z - z[:, :1]).abs().amax() > 1e-3, "APE gives every frame its own position"


@torch.no_grad()
def test_ape_positions_are_only_its_additive_embedding():
    """wo_rope's block = the position-free layers on ``x + pos_embed``: with the embedding zeroed
    it is permutation-equivariant; with it, it is not."""
    ape = _ape()
    x = _x(6, seed=3)
    perm = torch.tensor([4, 1, 5, 0, 3, 2])
    assert (ape(x[:, perm]) - ape(x)[:, perm]).abs().amax() > 1e-3
    pos = ape.pos_embed.detach().clone()
    ape.pos_embed.data.zero_()
    torch.testing.assert_close(ape(x[:, perm]), ape(x)[:, perm], rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(ape(x + pos[:6]), _ape()(x), rtol=1e-9, atol=1e-9)


def test_wo_rope_recipe_is_ape_sliding():
    assert load_recipe(RECIPES / "ablations" / "wo_rope.yaml").model.temporal.name == "ape_sliding"
    assert load_recipe(RECIPES / "full.yaml").model.temporal.name == "rope_local"
