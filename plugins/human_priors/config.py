"""Options of the built-in human priors (a light module: no torch, read by `tho config`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass
class GVHMRConfig:
    """Where the GVHMR results are and how to turn them into the project's human."""

    results_dir: str = ""
    mesh: Literal["direct", "smplx2smpl"] = "direct"
    smplx2smpl: str = ""
    smplx_model_dir: str = ""
    match_intrinsics: bool = True


@dataclass
class OracleConfig:
    """Noise levels (standard deviations) of the oracle prior; all zero = exact ground truth."""

    body_rot_deg: float = 5.0
    root_rot_deg: float = 3.0
    transl_m: float = 0.02
    depth_m: float = 0.08
    betas: float = 0.3
    smoothness: float = 8.0
    seed: int = 0
