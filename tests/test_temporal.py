"""Temporal blocks: the properties of TIAT that follow from the paper (Sec. 3.4), the chunked
local attention against a dense reference, and the APE / sliding-window ablation."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from tho import registry
from tho.nn import MultiHeadAttention, RotaryEmbedding, apply_rotary, local_attention
from tho_plugins.temporal.ape_sliding import APESlidingConfig, APESlidingTransformer
from tho_plugins.temporal.rope_local import RopeLocalConfig, RopeLocalTIAT

DIM = 32


def _tiat(layers=2, window=4, norm_first=True) -> RopeLocalTIAT:
    torch.manual_seed(0)
    return RopeLocalTIAT(RopeLocalConfig(layers=layers, heads=4, window=window, norm_first=norm_first), dim=DIM).eval()


def _dense_reference(q, k, v, window, key_mask):
    T = q.shape[2]
    t = torch.arange(T)
    band = (t[:, None] - t[None, :]).abs() < window
    valid = torch.ones(q.shape[0], T, dtype=torch.bool) if key_mask is None else key_mask
    allowed = (band & valid[:, None, None, :]) | torch.eye(T, dtype=torch.bool)
    return F.scaled_dot_product_attention(q, k, v, attn_mask=allowed)


@pytest.mark.parametrize("T", [1, 3, 4, 5, 13, 40])
@pytest.mark.parametrize("window", [1, 2, 4, 7])
def test_chunked_local_attention_equals_dense_masked_reference(T, window):
    g = torch.Generator().manual_seed(T * 10 + window)
    q, k, v = (torch.randn(2, 3, T, 8, generator=g, dtype=torch.float64) for _ in range(3))
    key_mask = torch.rand(2, T, generator=g) > 0.3
    for m in (None, key_mask):
        torch.testing.assert_close(local_attention(q, k, v, window, m), _dense_reference(q, k, v, window, m))


def test_rope_scores_depend_only_on_relative_time():
    rope = RotaryEmbedding(8)
    q, k = torch.randn(8), torch.randn(8)

    def score(t, s):
        cq, sq = rope(torch.tensor([t]))
        ck, sk = rope(torch.tensor([s]))
        return (apply_rotary(q[None], cq, sq) * apply_rotary(k[None], ck, sk)).sum()

    torch.testing.assert_close(score(3, 7), score(103, 107), atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(score(10, 2), score(50, 42), atol=1e-4, rtol=1e-4)
    assert not torch.allclose(score(3, 7), score(3, 8), atol=1e-3)


@pytest.mark.parametrize("norm_first", [True, False])
def test_tiat_is_translation_invariant_in_time(norm_first):
    """Shifting the whole sequence (prepending frames) leaves outputs beyond the receptive field
    of the new start unchanged: there is no absolute position anywhere."""
    tiat = _tiat(norm_first=norm_first)
    x = torch.randn(1, 30, DIM)
    prefix = torch.randn(1, 5, DIM)
    y = tiat(x)
    y_shift = tiat(torch.cat([prefix, x], dim=1))[:, 5:]
    rf = tiat.receptive_field
    torch.testing.assert_close(y_shift[:, rf:], y[:, rf:], atol=1e-5, rtol=1e-5)
    assert not torch.allclose(y_shift[:, :1], y[:, :1], atol=1e-4)


def test_tiat_receptive_field_is_layers_times_window_minus_one():
    tiat = _tiat(layers=2, window=4)
    assert tiat.receptive_field == 2 * 3
    T, s = 30, 14
    x = torch.randn(1, T, DIM)
    x2 = x.clone()
    x2[0, s] += torch.randn(DIM)
    changed = (tiat(x2) - tiat(x)).abs().amax(dim=-1)[0] > 1e-6
    expected = (torch.arange(T) - s).abs() <= tiat.receptive_field
    assert torch.equal(changed, expected)


def test_tiat_padding_mask_is_honoured():
    tiat = _tiat()
    x = torch.randn(2, 12, DIM)
    mask = torch.ones(2, 12, dtype=torch.bool)
    mask[1, 8:] = False
    y = tiat(x, mask)
    x2 = x.clone()
    x2[1, 8:] = float("nan")  # padded frames may hold anything
    y2 = tiat(x2, mask)
    torch.testing.assert_close(y2[1, :8], y[1, :8])
    torch.testing.assert_close(y2[1, :8], tiat(x[1:, :8])[0])  # as if the padding were not there
    assert torch.isfinite(y2).all()


def test_local_attention_memory_is_linear_in_length(monkeypatch):
    """No T x T score matrix: every attention call scores O(T * L) query-key pairs."""
    import tho.nn.banded as la

    pairs = []
    sdpa = la.F.scaled_dot_product_attention

    def recording(q, k, v, **kw):
        pairs.append(q.shape[:-1].numel() * k.shape[-2])
        return sdpa(q, k, v, **kw)

    monkeypatch.setattr(la.F, "scaled_dot_product_attention", recording)
    T, L = 3000, 8
    attn = MultiHeadAttention(DIM, 4).eval()
    with torch.no_grad():
        y, _ = attn(torch.randn(1, T, DIM), window=L, key_mask=torch.ones(1, T, dtype=torch.bool))
    assert torch.isfinite(y).all() and len(pairs) == 1
    assert pairs[0] <= 4 * T * 3 * L  # heads x T queries x (3L - 2) keys


def test_ape_sliding_windows_and_training_limit():
    torch.manual_seed(0)
    ape = APESlidingTransformer(APESlidingConfig(layers=2, heads=4, window=8), dim=DIM)
    assert ape.stride == 4 and ape.receptive_field == 7
    assert ape.window_starts(20) == [0, 4, 8, 12]
    assert ape.window_starts(19) == [0, 4, 8, 11]
    x = torch.randn(1, 20, DIM)
    with pytest.raises(ValueError, match="clip_len"):
        ape.train()(x)
    ape.eval()
    y = ape(x)
    # frame 10: nearest window centre is that of the window starting at 8 (centre 11.5 vs 7.5)
    torch.testing.assert_close(y[:, 10], ape(x[:, 8:16])[:, 2])
    # frame 1: first window; frame 19: last window
    torch.testing.assert_close(y[:, 1], ape(x[:, 0:8])[:, 1])
    torch.testing.assert_close(y[:, 19], ape(x[:, 12:20])[:, 7])
    # an output depends only on the frames of its window
    x2 = x.clone()
    x2[:, 0] += 1.0
    torch.testing.assert_close(ape(x2)[:, 12:], y[:, 12:])


def test_ape_uses_absolute_positions_and_honours_padding():
    torch.manual_seed(0)
    ape = APESlidingTransformer(APESlidingConfig(layers=1, heads=4, window=8), dim=DIM).eval()
    x = torch.randn(1, 1, DIM).expand(1, 6, DIM)  # the same token at every frame
    y = ape(x)
    assert not torch.allclose(y[:, 0], y[:, 3], atol=1e-4)  # position matters (unlike RoPE-only)
    mask = torch.tensor([[True] * 4 + [False] * 2])
    x2 = torch.randn(1, 6, DIM)
    x3 = x2.clone()
    x3[:, 4:] = 7.0
    torch.testing.assert_close(ape(x2, mask)[:, :4], ape(x3, mask)[:, :4])


def test_registry_builds_temporal_blocks():
    none = registry.build("temporal", {"name": "none"}, dim=DIM)
    x = torch.randn(2, 5, DIM)
    assert none(x, None) is x and none.receptive_field == 0
    tiat = registry.build("temporal", {"name": "rope_local", "layers": 1, "heads": 4, "window": 3}, dim=DIM)
    assert tiat.receptive_field == 2 and tiat(x).shape == x.shape
    with pytest.raises(registry.ConfigError, match="model.temporal.windw"):
        registry.build("temporal", {"name": "rope_local", "windw": 3}, path="model.temporal", dim=DIM)
