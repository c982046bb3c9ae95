"""The synthetic world's generator options (tho/synth/options.py): each switches on exactly its
phenomenon, the defaults give the world as before, and bad values are refused with the key."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from conftest import DEMO, run_tho
from tho.synth import WorldOptions
from tho.synth.options import perturb_mask

SMALL = dict(sequences=3, frames=12, seed=3, width=48, height=36, workers=1)


def _world(tmp_path, name, size=None, **options):
    from tho.synth import generate_world

    kw = dict(SMALL, **(size or {}))
    return generate_world(tmp_path / name, options=WorldOptions(**options) if options else None, **kw)


def _fits(root, seq):
    base = root / "behave-30fps-params-v1" / seq
    return np.load(base / "smpl_fit_all.npz"), np.load(base / "object_fit_all.npz")


def _mask(path):
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


WORLDS = {  # the default world, the same with every option spelled out at its default, both
    # motion options (they touch disjoint parts: the walk before the stop, the motion after the
    # grasp), and noisy masks
    "default": {},
    "explicit": dict(walk_m=(0.6, 1.0), speed=1.0, mask_noise_px=0.0),
    "changed": dict(walk_m=(0.0, 0.0), speed=2.0),
    # masks are compared at a size where 2 px is a boundary error, not most of the object
    "clean_96": dict(size=dict(sequences=2, width=96, height=72)),
    "noisy_96": dict(size=dict(sequences=2, width=96, height=72), mask_noise_px=2.0),
}


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    """``worlds[name]``: generated on first use (a test needs only its own)."""
    tmp = tmp_path_factory.mktemp("world-options")

    class Lazy(dict):
        def __missing__(self, name):
            self[name] = _world(tmp, name, **WORLDS[name])
            return self[name]

    return Lazy()


def _seqs(root):
    return sorted(p.name for p in (root / "sequences").iterdir())


def test_defaults_are_the_world_as_before(worlds):
    """Default options are not recorded and change no file: worlds made earlier stay valid."""
    a, b = worlds["default"], worlds["explicit"]
    ma, mb = (json.loads((w / "synth_manifest.json").read_text()) for w in (a, b))
    assert "options" not in ma["params"] and ma == mb
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_walk_and_speed(worlds):
    """walk_m = [0, 0]: the first frame's person stands near the object (the default walks 0.6-1.0
    m in); speed = 2: the object moves twice as far after the grasp; before it, nothing changes."""
    moved = 0
    for seq in _seqs(worlds["default"]):
        (h0, o0), (h1, o1) = _fits(worlds["default"], seq), _fits(worlds["changed"], seq)
        d_default = np.linalg.norm((h0["trans"][0] - o0["trans"][0])[[0, 2]])
        d_near = np.linalg.norm((h1["trans"][0] - o1["trans"][0])[[0, 2]])
        assert d_near < d_default - 0.4, (seq, d_near, d_default)
        np.testing.assert_allclose(o1["trans"][:6], o0["trans"][:6], atol=1e-5)  # at rest, then grasped
        if seq.endswith(("_carry", "_push")):  # these walk on with the object (a lift does not)
            s0, s1 = (np.linalg.norm((o["trans"][-1] - o["trans"][0])[[0, 2]]) for o in (o0, o1))
            assert s1 > 1.3 * s0, (seq, s0, s1)
            moved += 1
    assert moved >= 1
    manifest = json.loads((worlds["changed"] / "synth_manifest.json").read_text())
    assert manifest["params"]["options"] == {"walk_m": [0.0, 0.0], "speed": 2.0}


def test_mask_noise_perturbs_only_the_input_masks(worlds):
    from tho.synth.sequence import frame_name

    ious = []
    for seq in _seqs(worlds["clean_96"]):
        clean, noisy = worlds["clean_96"] / "sequences" / seq, worlds["noisy_96"] / "sequences" / seq
        for f in range(SMALL["frames"]):
            # the full object mask and the image stay exact
            for name in ("k1.obj_rend_full.png", "k1.color.jpg"):
                assert (clean / frame_name(f) / name).read_bytes() == (noisy / frame_name(f) / name).read_bytes()
            for name in ("k1.person_mask.png", "k1.obj_rend_mask.png"):
                a = _mask(clean / frame_name(f) / name) > 0
                b = _mask(noisy / frame_name(f) / name) > 0
                if a.sum() > 60:
                    ious.append((a & b).sum() / (a | b).sum())
    # 2 px of boundary noise on masks of 60-500 pixels: every one changes; a compact one keeps most
    # of itself (a circle of radius 10: IoU ~0.6), slivers behind the body may vanish
    ious = np.array(ious)
    assert len(ious) >= 5 and (ious < 1).all() and 0.25 < np.median(ious) < 0.95, ious
    for seq in _seqs(worlds["clean_96"]):  # and so do the annotations
        (h0, o0), (h1, o1) = _fits(worlds["clean_96"], seq), _fits(worlds["noisy_96"], seq)
        np.testing.assert_array_equal(h0["poses"], h1["poses"])
        np.testing.assert_array_equal(o0["trans"], o1["trans"])


def test_perturb_mask_is_boundary_noise():
    m = np.zeros((60, 80), np.uint8)
    cv2.circle(m, (40, 30), 18, 255, -1)
    assert np.array_equal(perturb_mask(m, np.random.default_rng(0), 0.0), m)
    a = perturb_mask(m, np.random.default_rng(0), 2.0)
    assert np.array_equal(a, perturb_mask(m, np.random.default_rng(0), 2.0))  # deterministic
    on, off = a > 0, m > 0
    assert on.sum() != off.sum() or (on != off).any()
    dist_in = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    dist_out = cv2.distanceTransform(255 - m, cv2.DIST_L2, 5)
    assert on[dist_in > 10].all() and not on[dist_out > 10].any()  # only near the boundary


@pytest.mark.parametrize(
    "override, key",
    [("data.world.speed=0", "data.world"), ("data.world.walk_m=[1.0,0.5]", "data.world"),
     ("data.world.mask_noise_px=-1", "data.world"), ("data.world.colour=1", "data.world.colour")],
)
def test_bad_world_options_are_refused(override, key):
    r = run_tho("config", str(DEMO), override, check=False)
    assert r.returncode != 0
    assert key in r.stderr and "Traceback" not in r.stderr, r.stderr
