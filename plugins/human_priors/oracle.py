"""``oracle``: the ground truth, degraded like a video human-motion estimator.

THO starts from GVHMR's human motion (paper Sec. 3.1). Where no GVHMR results exist (the
synthetic world, ablations of the prior's quality) this prior returns the ground-truth SMPL
parameters plus noise with the error structure of such an estimator: smooth in time (Gaussian
correlation over ``smoothness`` frames), per-joint rotation errors, a root orientation error,
small image-plane translation errors and a larger error along the camera ray through the pelvis
(monocular depth ambiguity, which barely moves the projection), and one shape error per sequence.
The noise is seeded by (``seed``, sequence name): the same sequence always gets the same prior,
as a fixed estimator's output would be.
"""

from __future__ import annotations

import zlib

import numpy as np
import torch
from scipy.ndimage import correlate1d

from tho.data.body import record_gt_pelvis
from tho.data.record import SequenceRecord
from tho.geometry import np_axis_angle_to_matrix

from .config import OracleConfig  # noqa: F401 -- light module (tho plugins list / tho config)


def correlated_noise(rng: np.random.Generator, length: int, dims: int, smoothness: float) -> np.ndarray:
    """``[length, dims]`` stationary noise of unit standard deviation, Gaussian-correlated in time.

    White noise filtered by a Gaussian of ``smoothness`` frames (sigma) whose weights are scaled
    to unit energy, so the output's marginal variance is exactly 1 for any ``smoothness``.
    """
    if smoothness <= 0:
        return rng.standard_normal((length, dims))
    radius = int(np.ceil(4 * smoothness))
    x = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (x / smoothness) ** 2)
    kernel /= np.sqrt((kernel**2).sum())
    white = rng.standard_normal((length + 2 * radius, dims))
    return correlate1d(white, kernel, axis=0, mode="constant")[radius : radius + length]


class OraclePrior:
    """Ground-truth human motion plus temporally correlated, depth-biased noise."""

    def __init__(self, cfg: OracleConfig, *, body_model: torch.nn.Module):
        self.cfg = cfg
        self.body_model = body_model

    def __call__(self, record: SequenceRecord) -> dict[str, np.ndarray]:
        """Prior SMPL parameters over ``record``'s frames: ``global_orient [T, 3, 3]``,
        ``body_pose [T, 21, 3, 3]``, ``betas [T, 10]``, ``transl [T, 3]``."""
        gt = record.gt
        if gt is None:
            raise ValueError(
                f"the oracle human prior needs ground truth, and sequence {record.name} has none; "
                "use the gvhmr prior (data.human_prior.name=gvhmr) for videos without annotations"
            )
        cfg = self.cfg
        n = len(gt)
        rng = np.random.default_rng([cfg.seed, zlib.crc32(record.name.encode())])

        def noise(dims: int) -> np.ndarray:
            return correlated_noise(rng, n, dims, cfg.smoothness)

        body_aa = noise(21 * 3).reshape(n, 21, 3) * np.deg2rad(cfg.body_rot_deg)
        root_aa = noise(3) * np.deg2rad(cfg.root_rot_deg)
        body_pose = gt.body_pose @ np_axis_angle_to_matrix(body_aa)  # joint-local errors
        global_orient = np_axis_angle_to_matrix(root_aa) @ gt.global_orient  # camera-frame error
        betas = gt.betas + rng.standard_normal(10).astype(np.float32) * cfg.betas

        pelvis = record_gt_pelvis(self.body_model, record)
        ray = pelvis / np.linalg.norm(pelvis, axis=1, keepdims=True).clip(min=1e-6)
        shift = noise(1) * cfg.depth_m * ray
        shift[:, :2] += noise(2) * cfg.transl_m
        return {
            "global_orient": global_orient.astype(np.float32),
            "body_pose": body_pose.astype(np.float32),
            "betas": betas.astype(np.float32),
            "transl": (gt.transl + shift).astype(np.float32),
        }
