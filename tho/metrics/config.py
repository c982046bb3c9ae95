"""The recipe's ``eval:`` section: how predictions are scored (paper Sec. 4.1)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

ProtocolName = Literal["tho", "vistracker", "window", "chore", "cari4d", "first_frame", "per_frame"]


@dataclass
class MetricsConfig:
    """Evaluation protocol of ``THOSystem`` (:mod:`tho.metrics.protocols`).

    Attributes:
        protocol: the primary protocol (validation and the top-level numbers of ``tho test``):
            ``tho`` (the paper's: first frame, combined vertices), ``window`` (VisTracker's
            paper), ``vistracker`` (VisTracker's code), ``chore`` (per frame), ``cari4d``
            (CARI4D's code); ``first_frame`` / ``per_frame`` are aliases of ``tho`` / ``chore``.
        protocols: further protocols ``tho test`` scores in the same pass (``[all]`` for every
            one; ``tho test --protocols`` sets it).
        plausibility: also compute penetration, contact, floating and foot skating
            (:mod:`tho.metrics.plausibility`) in ``tho test``.
        num_samples: area-uniform surface samples per mesh and frame for the Chamfer distances of
            ``tho`` and ``window`` (10,000 as VisTracker and CHORE; the peers' protocols keep
            their own, CARI4D 8,196).
        window: frames per alignment window of ``window`` and ``vistracker`` (300 = 10 s at 30 fps).
        seed: seed of the surface samples (with the sequence name and the frame).
        sampling: for ``tho`` and ``window``: ``independent`` samples of prediction and ground
            truth, as the reference code draws them (comparable to published numbers), or
            ``coupled`` (the same uniforms mapped onto both meshes; no sampling floor).
    """

    protocol: ProtocolName = "tho"
    protocols: list[Literal[ProtocolName, "all"]] = field(default_factory=list)
    plausibility: bool = False
    num_samples: int = 10_000
    window: int = 300
    seed: int = 0
    sampling: Literal["independent", "coupled"] = "independent"
