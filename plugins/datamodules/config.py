"""Options of the built-in datamodules (a light module: no torch, read by `tho config`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from tho.data.config import DataConfig
from tho.synth.options import WorldOptions


def _default_test_subjects() -> list[int]:
    return [9, 10]


def _default_fit_files() -> list[str]:
    return ["res_1.pkl", "res_2.pkl"]


@dataclass
class BehaveConfig(DataConfig):
    """Where the BEHAVE tree is and how to read it (paths relative to ``root`` unless absolute)."""

    root: str = ""
    split: str = "split.json"
    view: int = 1
    sequences_dir: str = "sequences"
    params_dir: str = "behave-30fps-params-v1"
    calibs_dir: str = "calibs"
    split_gap_s: float = 0.5
    min_frames: int = 8
    min_visible_ratio: float = 0.0
    missing_sequences: Literal["error", "skip"] = "error"
    verify_frames: bool = True


@dataclass
class InterCapConfig(DataConfig):
    """Where the InterCap tree is and how to read it (paths relative to ``root`` unless absolute).

    ``calib_dir``: empty picks ``<calib_root>/calibration_<set>`` per sequence
    (:func:`calibration_set`); a folder pins that one for every sequence.
    """

    root: str = ""
    camera: int = 1
    images_dir: str = "RGBD_Images"
    fits_dir: str = "Res"
    fit_files: list[str] = field(default_factory=_default_fit_files)
    calib_root: str = "Data"
    calib_dir: str = ""
    image_size: tuple[int, int] = (1920, 1080)
    test_subjects: list[int] = field(default_factory=_default_test_subjects)
    split: str = ""
    hand_flat_mean: bool = False
    min_frames: int = 8


@dataclass
class SyntheticConfig(BehaveConfig):
    """The world's size (``sequences`` x ``frames`` at ``width`` x ``height``) and seed, plus
    every ``behave`` reading option."""

    root: str = "data/synthetic"
    sequences: int = 24
    frames: int = 90
    world_seed: int = 0
    width: int = 320
    height: int = 240
    # generator phenomena (approach walk, fast motion, noisy masks): tho/synth/options.py
    world: WorldOptions = field(default_factory=WorldOptions)
