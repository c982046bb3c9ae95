"""Human priors: the oracle's noise model and the GVHMR result reader."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from fixtures.behave_tree import K, write_body_model, write_gvhmr_smplx
from scipy.spatial.transform import Rotation

from tho import registry
from tho.data import GroundTruth, SequenceRecord
from tho.data.body import pelvis_joints
from tho.geometry import project


@pytest.fixture(scope="module")
def body(tmp_path_factory):
    root = write_body_model(tmp_path_factory.mktemp("bm"))
    return registry.build("body_model", {"name": "smplh", "model_dir": str(root)})


def make_record(n: int, name: str = "Date01_Sub01_boxmedium_hand", source_index=None, num_source=None, seed=0):
    rng = np.random.default_rng(seed)
    rot = Rotation.from_rotvec(0.2 * rng.standard_normal((n * 22, 3))).as_matrix().reshape(n, 22, 3, 3)
    gt = GroundTruth(
        global_orient=rot[:, 0],
        body_pose=rot[:, 1:],
        betas=rng.standard_normal((n, 10)),
        transl=np.stack([0.2 * np.ones(n), -0.1 * np.ones(n), np.linspace(2.5, 3.0, n)], 1),
        obj_R=np.broadcast_to(np.eye(3), (n, 3, 3)),
        obj_T=np.zeros((n, 3)),
    )
    idx = np.arange(n) if source_index is None else np.asarray(source_index)
    return SequenceRecord(
        name=name,
        category="boxmedium",
        gender="male",
        frame_ids=[str(i) for i in idx],
        image_paths=[""] * n,
        human_mask_paths=[""] * n,
        object_mask_paths=[""] * n,
        K=K,
        image_size=(64, 48),
        template_root="",
        source_index=idx,
        num_source_frames=num_source or n,
        gt=gt,
    )


def angles(Ra, Rb):
    return np.linalg.norm(Rotation.from_matrix((np.swapaxes(Ra, -1, -2) @ Rb).reshape(-1, 3, 3)).as_rotvec(), axis=-1)


# ------------------------------------------------------------------------------------ oracle
def oracle(body, **cfg):
    return registry.build("human_prior", {"name": "oracle", **cfg}, body_model=body)


def test_oracle_without_noise_is_the_ground_truth(body):
    rec = make_record(20)
    out = oracle(body, body_rot_deg=0, root_rot_deg=0, transl_m=0, depth_m=0, betas=0)(rec)
    for k in ("global_orient", "body_pose", "betas", "transl"):
        np.testing.assert_allclose(out[k], getattr(rec.gt, k), atol=1e-5)
        assert out[k].dtype == np.float32


def test_oracle_noise_levels_smoothness_and_seeding(body):
    rec = make_record(800)
    prior = oracle(body, body_rot_deg=6, root_rot_deg=4, transl_m=0.03, depth_m=0.1, betas=0.5, smoothness=10)
    out = prior(rec)
    root = angles(out["global_orient"], rec.gt.global_orient)  # |axis-angle| of a 3-D Gaussian: mean 1.6 sigma
    assert np.rad2deg(root.mean()) == pytest.approx(4 * 1.596, rel=0.25)
    joints = angles(out["body_pose"], rec.gt.body_pose)
    assert np.rad2deg(joints.mean()) == pytest.approx(6 * 1.596, rel=0.1)
    err = out["transl"] - rec.gt.transl
    assert np.abs(np.diff(err, axis=0)).mean() < 0.2 * np.abs(err).mean()  # smooth in time
    assert err[:, 2].std() > 1.5 * err[:, 0].std()  # depth-biased
    np.testing.assert_allclose(np.ptp(out["betas"] - rec.gt.betas, axis=0), 0, atol=1e-6)  # one shape error
    again = prior(rec)
    np.testing.assert_array_equal(again["transl"], out["transl"])
    other = prior(make_record(800, name="Date01_Sub01_boxmedium_lift"))
    assert not np.allclose(other["transl"], out["transl"])
    white = oracle(body, smoothness=0)(rec)["transl"] - rec.gt.transl
    assert np.abs(np.diff(white, axis=0)).mean() > 0.8 * np.abs(white).mean()


def test_oracle_depth_noise_keeps_the_pelvis_on_its_ray(body):
    rec = make_record(30)
    out = oracle(body, body_rot_deg=0, root_rot_deg=0, transl_m=0, depth_m=0.3, betas=0)(rec)
    gt_pelvis = pelvis_joints(body, rec.gt.global_orient, rec.gt.body_pose, rec.gt.betas, rec.gt.transl, "male")
    pelvis = pelvis_joints(body, out["global_orient"], out["body_pose"], out["betas"], out["transl"], "male")
    assert np.abs(pelvis - gt_pelvis).max() > 0.05
    np.testing.assert_allclose(project(K, pelvis[:, None]), project(K, gt_pelvis[:, None]), atol=1e-3)


def test_oracle_needs_ground_truth(body):
    rec = make_record(5)
    rec.gt = None
    with pytest.raises(ValueError, match="gvhmr"):
        oracle(body)(rec)


# ------------------------------------------------------------------------------------ gvhmr
def write_result(root, video: str, n: int, K_full=K, seed=1):
    rng = np.random.default_rng(seed)
    params = {
        "body_pose": torch.tensor(0.1 * rng.standard_normal((n, 63)), dtype=torch.float32),
        "betas": torch.tensor(np.broadcast_to(rng.standard_normal(10), (n, 10)).copy(), dtype=torch.float32),
        "global_orient": torch.tensor(
            Rotation.from_euler("x", np.full((n, 1), np.pi)).as_rotvec(), dtype=torch.float32
        ),
        "transl": torch.tensor(np.stack([np.zeros(n), np.zeros(n), np.linspace(2, 3, n)], 1), dtype=torch.float32),
    }
    (root / video).mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "smpl_params_incam": params,
            "smpl_params_global": params,
            "K_fullimg": torch.tensor(np.broadcast_to(K_full, (n, 3, 3)).copy(), dtype=torch.float32),
        },
        root / video / "hmr4d_results.pt",
    )
    return {k: v.numpy() for k, v in params.items()}


def gvhmr(body, root, **cfg):
    return registry.build("human_prior", {"name": "gvhmr", "results_dir": str(root), **cfg}, body_model=body)


def test_gvhmr_reads_the_frames_of_the_record(body, tmp_path):
    rec = make_record(4, source_index=[0, 2, 5, 6], num_source=8)
    params = write_result(tmp_path, rec.name, 8)
    out = gvhmr(body, tmp_path)(rec)
    idx = rec.source_index
    np.testing.assert_allclose(out["transl"], params["transl"][idx], atol=1e-6)
    np.testing.assert_allclose(out["betas"], params["betas"][idx], atol=1e-6)
    expect = Rotation.from_rotvec(params["body_pose"][idx].reshape(-1, 3)).as_matrix().reshape(4, 21, 3, 3)
    np.testing.assert_allclose(out["body_pose"], expect, atol=1e-5)
    assert out["global_orient"].shape == (4, 3, 3) and "vertices" not in out


def test_gvhmr_moves_a_default_intrinsics_result_into_the_dataset_camera(body, tmp_path):
    rec = make_record(6)
    K_g = np.array([[150.0, 0, 32.0], [0, 150.0, 24.0], [0, 0, 1]])  # GVHMR's own guess
    write_result(tmp_path, rec.name, 6, K_full=K_g)
    raw = gvhmr(body, tmp_path, match_intrinsics=False)(rec)
    out = gvhmr(body, tmp_path)(rec)
    p_raw = pelvis_joints(body, raw["global_orient"], raw["body_pose"], raw["betas"], raw["transl"], "male")
    p = pelvis_joints(body, out["global_orient"], out["body_pose"], out["betas"], out["transl"], "male")
    np.testing.assert_allclose(project(K, p[:, None]), project(K_g, p_raw[:, None]), atol=1e-3)
    np.testing.assert_allclose(p[:, 2], p_raw[:, 2] * 60.0 / 150.0, rtol=1e-4)
    np.testing.assert_allclose(out["global_orient"], raw["global_orient"])


def test_gvhmr_missing_or_short_results_are_clear_errors(body, tmp_path):
    rec = make_record(5, num_source=9)
    with pytest.raises(FileNotFoundError, match=rec.name):
        gvhmr(body, tmp_path)(rec)
    write_result(tmp_path, rec.name, 7)
    with pytest.raises(ValueError, match=r"too short: 7 frames.*has 9"):
        gvhmr(body, tmp_path)(rec)
    with pytest.raises(ValueError, match="results_dir"):
        registry.build("human_prior", {"name": "gvhmr"}, body_model=body)
    (tmp_path / "broken").mkdir()
    torch.save({"smpl_params_global": {}}, tmp_path / "broken" / "hmr4d_results.pt")
    with pytest.raises(ValueError, match="smpl_params_incam"):
        gvhmr(body, tmp_path)(make_record(3, name="broken"))
    with pytest.raises(FileNotFoundError, match="smplx2smpl"):
        gvhmr(body, tmp_path, mesh="smplx2smpl")


def test_gvhmr_maps_the_smplx_mesh_to_smpl_topology(body, tmp_path):
    smplx_dir = write_gvhmr_smplx(tmp_path / "models")
    n_out = body.num_vertices
    rows = np.arange(n_out)
    cols = (rows * 97) % 10475  # each output vertex copies one SMPL-X vertex
    matrix = torch.sparse_coo_tensor(np.stack([rows, cols]), torch.ones(n_out), (n_out, 10475), check_invariants=True)
    torch.save(matrix, tmp_path / "smplx2smpl_sparse.pt")
    rec = make_record(3)
    write_result(tmp_path / "res", rec.name, 3)
    prior = gvhmr(
        body,
        tmp_path / "res",
        mesh="smplx2smpl",
        smplx2smpl=str(tmp_path / "smplx2smpl_sparse.pt"),
        smplx_model_dir=str(smplx_dir),
    )
    out = prior(rec)
    assert out["vertices"].shape == (3, n_out, 3)
    import smplx

    model = smplx.SMPLX(
        str(smplx_dir / "smplx" / "SMPLX_NEUTRAL.npz"),
        num_betas=10,
        use_pca=True,
        num_pca_comps=12,
        flat_hand_mean=False,
        batch_size=3,
    )
    res = torch.load(tmp_path / "res" / rec.name / "hmr4d_results.pt", weights_only=False)["smpl_params_incam"]
    full = model(**res).vertices.detach().numpy()
    np.testing.assert_allclose(out["vertices"], full[:, cols], atol=1e-5)
