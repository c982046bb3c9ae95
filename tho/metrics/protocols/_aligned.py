"""The shared body of the protocols that differ only in how many frames share one similarity
transform (fitted on the combined human + object vertices, :mod:`tho.metrics.alignment`)."""

from __future__ import annotations

from typing import Sequence

import torch

from ..alignment import acceleration_segments, fit_alignment
from ..chamfer import Backend
from ..sequence import METRIC_KEYS, MetricInputError, SequenceErrors
from .base import HOISequence, Protocol, score_aligned, wanted


class CombinedFitProtocol(Protocol):
    """Similarity Procrustes (no reflection, least-squares scale) on human + object vertices."""

    alignment: str  # "first_frame", "window" or "per_frame" of tho.metrics.alignment

    def evaluate(
        self,
        seq: HOISequence,
        *,
        num_samples: int | None = None,
        window: int = 300,
        seed: int = 0,
        sampling: str | None = None,
        backend: Backend = "auto",
        keys: Sequence[str] = METRIC_KEYS,
    ) -> SequenceErrors:
        keys = wanted(self, keys)
        seq.check()
        pred_h, gt_h = seq.pred_h, seq.gt_h.double()
        pred_o, gt_o = seq.pred_o, seq.gt_o.double()
        try:
            tr = fit_alignment(torch.cat([pred_h, pred_o], 1), torch.cat([gt_h, gt_o], 1), self.alignment, window)
        except ValueError as exc:
            raise MetricInputError(f"sequence {seq.name!r}: cannot align the prediction ({exc})") from exc
        return score_aligned(
            seq.name, tr.apply(pred_h.double()), gt_h, seq.faces_h, tr.apply(pred_o.double()), gt_o, seq.faces_o,
            acc_segments=acceleration_segments(seq.num_frames, self.alignment, window), keys=keys,
            num_samples=self.samples(num_samples), seed=seed, sampling=self.sampling_mode(sampling),
            backend=backend, category=seq.category,
        )
