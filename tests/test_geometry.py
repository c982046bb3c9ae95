"""Crop geometry: K_crop agrees with the crop image op, interaction boxes cover the masks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from tho.data import CropConfig, crop_affine, crop_box, crop_frame
from tho.geometry import crop_intrinsics, full_frame_box, interaction_box, project

K = np.array([[500.0, 0, 321.3], [0, 480.0, 239.7], [0, 0, 1]], dtype=np.float64)


@pytest.mark.parametrize("box", [(300.0, 200.0, 150.0), (40.0, 30.0, 333.0), (600.0, 450.0, 90.5)])
def test_crop_intrinsics_match_cropping_the_projection(box):
    """Analytically: projecting with K_crop = mapping the full-image projection into the crop."""
    rng = np.random.default_rng(0)
    X = rng.uniform([-1, -1, 2], [1, 1, 5], (50, 3))
    size = 128
    box = np.array(box)
    Kc = crop_intrinsics(K, box, size)
    full = project(K, X)
    expected = (full - (box[:2] - box[2] / 2)) * size / box[2]
    np.testing.assert_allclose(project(Kc, X), expected, atol=1e-9)
    M = crop_affine(box, size)
    np.testing.assert_allclose(full @ M[:, :2].T + M[:, 2], expected, atol=1e-9)
    # torch path of the same function
    Kt = crop_intrinsics(torch.tensor(K), torch.tensor(box), size)
    np.testing.assert_allclose(Kt.numpy(), Kc, atol=1e-9)


def test_crop_intrinsics_match_the_warp_affine_image_op():
    """A 3D point drawn as a blob in the full image lands, after warpAffine, where K_crop projects it."""
    W, H, size = 640, 480, 96
    X = np.array([[0.12, -0.05, 3.0], [-0.3, 0.2, 2.5], [0.05, 0.1, 4.0]])
    box = np.array([330.0, 250.0, 240.0])
    Kc = crop_intrinsics(K, box, size)
    ys, xs = np.mgrid[0:H, 0:W]
    cys, cxs = np.mgrid[0:size, 0:size]
    for point in X:
        u, v = project(K, point[None])[0]
        image = np.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * 8.0**2)).astype(np.float32)
        crop = cv2.warpAffine(image, crop_affine(box, size), (size, size), flags=cv2.INTER_LINEAR)
        centroid = np.array([(cxs * crop).sum(), (cys * crop).sum()]) / crop.sum()
        np.testing.assert_allclose(centroid, project(Kc, point[None])[0], atol=0.05)


def test_crop_frame_channels_and_zero_border():
    H, W = 60, 80
    rgb = np.full((H, W, 3), 200, np.uint8)
    human = np.zeros((H, W), np.uint8)
    human[10:30, 20:40] = 255
    obj = np.zeros((H, W), np.uint8)
    obj[35:50, 50:70] = 250  # JPEG-like foreground value
    box = np.array([40.0, 30.0, 100.0])  # larger than the image: border must be zero
    out = crop_frame(rgb, human, obj, box, 50)
    assert out.shape == (5, 50, 50) and out.dtype == np.uint8
    assert out[:3, 0, 0].tolist() == [0, 0, 0] and out[:3, 25, 25].tolist() == [200, 200, 200]
    assert set(np.unique(out[3:])) <= {0, 255}
    M = crop_affine(box, 50)
    cx, cy = M @ np.array([30.0, 20.0, 1.0])  # inside the human box
    assert out[3, int(round(cy)), int(round(cx))] == 255 and out[4, int(round(cy)), int(round(cx))] == 0


def test_interaction_box_covers_the_union_of_masks():
    rng = np.random.default_rng(1)
    for _ in range(5):
        H, W = 120, 160
        masks = np.zeros((2, H, W), bool)
        for m in masks:
            y, x = rng.integers(0, H - 20), rng.integers(0, W - 20)
            m[y : y + rng.integers(5, 20), x : x + rng.integers(5, 20)] = True
        pelvis = rng.uniform([0, 0], [W, H])
        for margin in (1.0, 1.3):
            cx, cy, side = interaction_box(pelvis, masks, margin=margin)
            assert (cx, cy) == pytest.approx(tuple(pelvis))
            ys, xs = np.nonzero(masks.any(0))
            # OpenCV convention: pixel i spans [i - 0.5, i + 0.5)
            assert xs.min() - 0.5 >= cx - side / 2 and xs.max() + 0.5 <= cx + side / 2
            assert ys.min() - 0.5 >= cy - side / 2 and ys.max() + 0.5 <= cy + side / 2
        # the crop made from it holds every mask pixel
        cfg = CropConfig(size=64, margin=1.0, min_side=4)
        box = crop_box(cfg, pelvis, masks[0].astype(np.uint8) * 255, masks[1].astype(np.uint8) * 255, (W, H))
        out = crop_frame(np.zeros((H, W, 3), np.uint8), masks[0] * 255, masks[1] * 255, box, 64)
        scale = 64 / box[2]
        assert out[3].sum() / 255 == pytest.approx(masks[0].sum() * scale**2, rel=0.35)


def test_full_frame_mode_is_the_padded_image():
    cfg = CropConfig(mode="full_frame", size=32)
    box = crop_box(cfg, np.array([5.0, 5.0]), np.zeros((48, 64), np.uint8), np.zeros((48, 64), np.uint8), (64, 48))
    np.testing.assert_allclose(box, full_frame_box(64, 48))
    assert box[2] == 64


def test_geometry_stays_fp32_under_bf16_autocast():
    """A bf16 projection is only good to ~2 px at u = 300 and a bf16 rigid transform to ~8 mm
    at 2 m: under autocast, tho.geometry computes in fp32 (and is untouched without autocast)."""
    from tho.geometry import apply_rigid, rot6d_to_matrix

    g = torch.Generator().manual_seed(0)
    Kt = torch.from_numpy(K).float()
    X = torch.randn(50, 3, generator=g) * 0.5 + torch.tensor([0.0, 0.0, 2.5])
    R = rot6d_to_matrix(torch.randn(6, generator=g))
    T = torch.tensor([0.1, -0.2, 0.3])
    want_uv, want_V = project(Kt, X), apply_rigid(X, R, T)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        uv, V = project(Kt, X), apply_rigid(X, R, T)
        half = project(Kt.bfloat16(), X.bfloat16())  # half-precision inputs are upcast, not kept
        bare = X @ R.T  # what the decorator prevents: autocast's bf16 matmul
    assert uv.dtype == V.dtype == half.dtype == torch.float32
    assert torch.equal(uv, want_uv) and torch.equal(V, want_V)
    assert (half - want_uv).abs().max() < 1.5  # only the bf16 rounding of the inputs
    assert bare.dtype == torch.bfloat16 and (bare - X @ R.T).abs().max() > 1e-3
