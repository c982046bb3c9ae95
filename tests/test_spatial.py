"""Spatial blocks: SCAT's equations (paper Sec. 3.3), its attention map, and the ablations."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from tho import registry
from tho_plugins.spatial.scat import SCAT, OcclusionRefinementOnly, SCATConfig

DIM = 32


def _scat(**kw) -> SCAT:
    torch.manual_seed(0)
    return SCAT(SCATConfig(heads=4, **kw), dim=DIM).eval()


def _stage_reference(stage, x, c):
    """``f~ = LN(x + MHA(x, c)); f = LN(f~ + FFN(f~))`` written out from the stage's weights."""
    a = stage.attn
    h, d = a.heads, a.head_dim
    q = a.q_proj(x).view(*x.shape[:2], h, d).transpose(1, 2)
    k = a.k_proj(c).view(*c.shape[:2], h, d).transpose(1, 2)
    v = a.v_proj(c).view(*c.shape[:2], h, d).transpose(1, 2)
    A = torch.softmax(q @ k.transpose(-1, -2) / d**0.5, dim=-1)
    att = a.out_proj((A @ v).transpose(1, 2).reshape(x.shape))
    f = F.layer_norm(x + att, (DIM,), stage.norm1.weight, stage.norm1.bias)
    f = F.layer_norm(f + stage.ffn(f), (DIM,), stage.norm2.weight, stage.norm2.bias)
    return f, A.mean(dim=1)


def test_scat_follows_the_paper_equations():
    scat = _scat()
    obj, human = torch.randn(3, 7, DIM), torch.randn(3, 11, DIM)
    with torch.no_grad():
        F_hat, _ = _stage_reference(scat.refinement, obj, obj)  # OR: MHSA on F^O
        f_obj, A = _stage_reference(scat.injection, F_hat, human)  # HI: q = F^, k = v = F^H
        scat.record_attention = True
        out = scat(obj, human)
    torch.testing.assert_close(out, f_obj, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(scat.last_attention, A, atol=1e-6, rtol=1e-5)
    assert scat.last_attention.shape == (3, 7, 11)
    torch.testing.assert_close(scat.last_attention.sum(-1), torch.ones(3, 7))


def test_attention_only_when_asked_and_same_output():
    scat = _scat()
    obj, human = torch.randn(2, 5, DIM), torch.randn(2, 9, DIM)
    fast = scat(obj, human)
    assert scat.last_attention is None
    scat.record_attention = True
    slow = scat(obj, human)
    assert scat.last_attention is not None
    torch.testing.assert_close(fast, slow, atol=1e-5, rtol=1e-5)


def test_scat_is_equivariant_to_object_order_and_invariant_to_human_order():
    scat = _scat()
    obj, human = torch.randn(2, 6, DIM), torch.randn(2, 9, DIM)
    po, ph = torch.randperm(6), torch.randperm(9)
    out = scat(obj, human)
    torch.testing.assert_close(scat(obj[:, po], human[:, ph]), out[:, po], atol=1e-5, rtol=1e-5)


def test_human_injection_uses_humans_and_or_only_does_not():
    torch.manual_seed(0)
    or_only = OcclusionRefinementOnly(SCATConfig(heads=4), dim=DIM).eval()
    scat = _scat()
    obj, h1, h2 = torch.randn(2, 6, DIM), torch.randn(2, 9, DIM), torch.randn(2, 9, DIM)
    assert not torch.allclose(scat(obj, h1), scat(obj, h2), atol=1e-4)
    torch.testing.assert_close(or_only(obj, h1), or_only(obj, h2))
    or_only.record_attention = True
    or_only(obj, h1)
    assert or_only.last_attention is None
    # the OR stage mixes object tokens: changing one token changes the others
    obj2 = obj.clone()
    obj2[:, 0] += 1.0
    assert not torch.allclose(or_only(obj2, h1)[:, 1:], or_only(obj, h1)[:, 1:], atol=1e-4)


def test_registry_builds_spatial_blocks():
    none = registry.build("spatial", {"name": "none"}, dim=DIM)
    obj = torch.randn(2, 4, DIM)
    assert none(obj, torch.randn(2, 3, DIM)) is obj and none.last_attention is None
    scat = registry.build("spatial", {"name": "scat", "heads": 8, "ffn_ratio": 2.0}, dim=DIM)
    assert scat.refinement.ffn.net[0].out_features == 2 * DIM and scat.refinement.attn.heads == 8
    with pytest.raises(registry.ConfigError, match="unknown config key 'model.spatial.head'"):
        registry.build("spatial", {"name": "scat", "head": 8}, path="model.spatial", dim=DIM)
