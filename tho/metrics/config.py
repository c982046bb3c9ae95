"""The recipe's ``eval:`` section: how predictions are scored (paper Sec. 4.1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass
class MetricsConfig:
    """Evaluation protocol of :class:`~tho.metrics.HOIMetrics`.

    Attributes:
        protocol: alignment before scoring: ``first_frame`` (the paper's, after CARI4D), ``window``
            (VisTracker) or ``per_frame`` (CHORE); see :mod:`tho.metrics.alignment`.
        num_samples: area-uniform surface samples per mesh and frame for the Chamfer distances
            (10,000 in VisTracker and CHORE; CARI4D uses 8,196).
        window: frames per alignment window of the ``window`` protocol (300 = 10 s at 30 fps).
        seed: seed of the surface samples (with the sequence name and the frame).
        sampling: ``independent`` samples of prediction and ground truth, as the reference code
            draws them (comparable to published numbers), or ``coupled`` (the same uniforms mapped
            onto both meshes; no sampling floor); see :mod:`tho.metrics.sequence`.
    """

    protocol: Literal["first_frame", "window", "per_frame"] = "first_frame"
    num_samples: int = 10_000
    window: int = 300
    seed: int = 0
    sampling: Literal["independent", "coupled"] = "independent"
