"""The plain metric functions against independent implementations (scipy, numpy, trimesh, by hand)."""

from __future__ import annotations

import numpy as np
import pytest
import roma
import torch
import trimesh
from scipy.spatial import cKDTree

from tho.metrics import (
    acceleration_error,
    chamfer_distance,
    nearest_neighbor_distances,
    sample_surface,
    similarity_procrustes,
    surface_uniforms,
    v2v_error,
)


def random_mesh(seed: int, n: int = 60) -> trimesh.Trimesh:
    """A random closed mesh: the convex hull of random points."""
    pts = np.random.default_rng(seed).normal(size=(n, 3))
    return trimesh.convex.convex_hull(pts)


def reference_chamfer(x: np.ndarray, y: np.ndarray) -> float:
    return cKDTree(y).query(x)[0].mean() + cKDTree(x).query(y)[0].mean()


# --------------------------------------------------------------------------- Chamfer
@pytest.mark.parametrize("backend", ["kdtree", "cdist"])
def test_chamfer_matches_ckdtree_on_random_mesh_samples(backend):
    a, b = random_mesh(0), random_mesh(1)
    frames_a = torch.tensor(a.vertices)[None].repeat(3, 1, 1)  # [3 frames, V, 3]
    frames_b = torch.tensor(b.vertices)[None].repeat(3, 1, 1)
    x = sample_surface(frames_a, torch.tensor(a.faces), surface_uniforms(700, 0, (3,)))
    y = sample_surface(frames_b, torch.tensor(b.faces), surface_uniforms(500, 1, (3,)))
    ours = chamfer_distance(x, y, backend=backend)
    ref = [reference_chamfer(x[i].numpy(), y[i].numpy()) for i in range(3)]
    assert ours.shape == (3,)
    np.testing.assert_allclose(ours.numpy(), ref, rtol=0, atol=1e-12)


def test_chamfer_backends_agree_and_nn_distances_exact():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 300, 3, generator=g, dtype=torch.float64) + 2.0  # a few metres out: no cancellation
    y = torch.rand(2, 450, 3, generator=g, dtype=torch.float64) + 2.0
    d_xy, d_yx = nearest_neighbor_distances(x, y, backend="kdtree")
    brute = torch.cdist(x, y, compute_mode="donot_use_mm_for_euclid_dist")
    torch.testing.assert_close(d_xy, brute.amin(2), rtol=0, atol=1e-14)
    torch.testing.assert_close(d_yx, brute.amin(1), rtol=0, atol=1e-14)
    torch.testing.assert_close(chamfer_distance(x, y, "kdtree"), chamfer_distance(x, y, "cdist"), rtol=0, atol=1e-14)


def test_chamfer_is_sum_of_means_not_squared_nor_halved():
    x = torch.zeros(1, 3, dtype=torch.float64)
    y = torch.tensor([[0.0, 0.0, 0.3]], dtype=torch.float64)
    assert float(chamfer_distance(x, y)) == pytest.approx(0.6)  # 0.3 each way, summed
    assert float(chamfer_distance(x, x)) == 0.0
    with pytest.raises(ValueError, match="empty"):
        chamfer_distance(x[:0], y)
    with pytest.raises(ValueError, match="backend"):
        chamfer_distance(x, y, backend="faiss")


# --------------------------------------------------------------------------- Procrustes
def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Closed-form Umeyama (1991), eqs. 34-42: dst ~ s R src + t."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = (xs**2).sum() / len(src)
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = np.trace(np.diag(D) @ S) / var_s
    return R, mu_d - s * R @ mu_s, s


def test_procrustes_matches_closed_form_umeyama_on_noisy_points():
    rng = np.random.default_rng(3)
    for trial in range(5):
        src = rng.normal(size=(40, 3))
        dst = 0.7 * src @ roma.random_rotmat(dtype=torch.float64).numpy().T + 0.3 + rng.normal(scale=0.2, size=(40, 3))
        if trial == 4:
            dst = src * np.array([-1.0, 1.0, 1.0])  # a mirror image: the best proper rotation, not a reflection
        R_ref, t_ref, s_ref = umeyama(src, dst)
        tr = similarity_procrustes(torch.tensor(src), torch.tensor(dst))
        np.testing.assert_allclose(tr.R.numpy(), R_ref, atol=1e-10)
        np.testing.assert_allclose(tr.t.numpy(), t_ref, atol=1e-10)
        assert float(tr.s) == pytest.approx(s_ref, abs=1e-10)
        assert float(torch.det(tr.R)) == pytest.approx(1.0, abs=1e-12)


def test_procrustes_recovers_known_similarity_batched():
    torch.manual_seed(0)
    src = torch.randn(4, 100, 3, dtype=torch.float64)
    R = roma.random_rotmat(4, dtype=torch.float64)
    s = torch.rand(4, dtype=torch.float64) * 2 + 0.5
    t = torch.randn(4, 3, dtype=torch.float64) * 3
    dst = s[:, None, None] * src @ R.transpose(-1, -2) + t[:, None]
    tr = similarity_procrustes(src.float(), dst.float())  # float32 inputs are solved in float64
    assert tr.R.dtype == torch.float64
    torch.testing.assert_close(tr.R, R, rtol=0, atol=1e-6)
    torch.testing.assert_close(tr.s, s, rtol=0, atol=1e-6)
    torch.testing.assert_close(tr.t, t, rtol=0, atol=1e-5)
    exact = similarity_procrustes(src, dst)
    torch.testing.assert_close(exact.apply(src), dst, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="coincide"):
        similarity_procrustes(torch.ones(5, 3), torch.randn(5, 3))


# --------------------------------------------------------------------------- V2V, acceleration
def test_v2v_by_hand():
    gt = torch.zeros(2, 2, 3)
    pred = torch.tensor([[[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]]])
    torch.testing.assert_close(v2v_error(pred, gt), torch.tensor([3.0, 1.0]))


def test_acceleration_error_by_hand():
    # vertex 0 moves along x: 0, 1, 0, 2 while the ground truth stays put; vertex 1 is exact
    gt = torch.zeros(4, 2, 3)
    pred = torch.zeros(4, 2, 3)
    pred[:, 0, 0] = torch.tensor([0.0, 1.0, 0.0, 2.0])
    # a[1] = 0 - 2*1 + 0 = -2, a[2] = 1 - 2*0 + 2 = 3; mean over the two vertices
    torch.testing.assert_close(acceleration_error(pred, gt), torch.tensor([1.0, 1.5]))
    # constant velocity is not acceleration
    line = torch.arange(5.0)[:, None, None] * torch.tensor([0.1, -0.2, 0.3])
    torch.testing.assert_close(acceleration_error(line, torch.zeros_like(line)), torch.zeros(3))
    assert acceleration_error(pred[:2], gt[:2]).numel() == 0


# --------------------------------------------------------------------------- surface sampling
def test_sampling_is_area_uniform_on_a_box():
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    pts = sample_surface(torch.tensor(box.vertices), torch.tensor(box.faces), surface_uniforms(60_000, 7))
    half = torch.tensor([0.5, 1.0, 1.5], dtype=torch.float64)
    on_face = (pts.abs() - half).abs() < 1e-12  # [N, 3]: which pair of faces each point lies on
    assert bool(on_face.any(1).all()), "every sample lies on the surface"
    inside = (pts.abs() <= half + 1e-12).all(1)
    assert bool(inside.all())
    areas = torch.tensor([2.0 * 3.0, 1.0 * 3.0, 1.0 * 2.0], dtype=torch.float64)  # face pairs normal to x, y, z
    frac = on_face.double().mean(0)
    torch.testing.assert_close(frac, areas / areas.sum(), rtol=0, atol=0.01)
    # uniform inside each face: the samples on +x have mean (0.5, 0, 0)
    plus_x = pts[on_face[:, 0] & (pts[:, 0] > 0)]
    torch.testing.assert_close(plus_x.mean(0), torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64), rtol=0, atol=0.02)


def test_sampling_matches_trimesh_distribution_on_random_mesh():
    mesh = random_mesh(5)
    n = 100_000
    ours = sample_surface(torch.tensor(mesh.vertices), torch.tensor(mesh.faces), surface_uniforms(n, 0)).numpy()
    theirs, _ = trimesh.sample.sample_surface(mesh, n, seed=0)
    # moments of two independent area-uniform samples agree within sampling error
    sd = ours.std(0) / np.sqrt(n)
    np.testing.assert_array_less(np.abs(ours.mean(0) - theirs.mean(0)), 6 * np.sqrt(2) * sd)
    np.testing.assert_allclose(np.cov(ours.T), np.cov(theirs.T), atol=0.02)


def test_sampling_is_seeded_and_batched():
    mesh = random_mesh(2)
    v, f = torch.tensor(mesh.vertices), torch.tensor(mesh.faces)
    a = sample_surface(v, f, surface_uniforms(100, (0, 5)))
    assert torch.equal(a, sample_surface(v, f, surface_uniforms(100, (0, 5))))
    assert not torch.equal(a, sample_surface(v, f, surface_uniforms(100, (0, 6))))
    # batched frames == frame by frame; the same uniforms on a scaled mesh give the scaled points
    frames = torch.stack([v, 2.0 * v])
    both = sample_surface(frames, f, surface_uniforms(100, (0, 5)))
    torch.testing.assert_close(both[0], a)
    torch.testing.assert_close(both[1], 2.0 * a)
    with pytest.raises(ValueError, match="area is zero"):
        sample_surface(torch.zeros(3, 3), torch.tensor([[0, 1, 2]]), surface_uniforms(10, 0))
