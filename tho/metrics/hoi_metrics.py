"""torchmetrics classes for THO's evaluation (paper Sec. 4.1, Table 1), correct under DDP.

:class:`HOIMetrics` scores whole sequences (one ``update`` per sequence) and keeps, per sequence,
the frame-weighted sums and frame counts of every metric plus its name and category, so it can
give the test-set averages (:meth:`HOIMetrics.compute`), per-sequence rows and per-category rows.
Those records are one "cat" state: torchmetrics' own synchronisation gathers them from every
rank (names travel inside the state as UTF-8 codes; no side channel), and the averages are
summed from the records in name order, so any split of the sequences over ranks gives
bit-identical numbers. Under DDP each sequence must reach exactly one rank
(:class:`tho.data.sharding.SequenceShardSampler`); a sequence seen twice is an error, not a
silently double-weighted average.

The single-metric classes (:class:`CDHuman`, :class:`CDObject`, :class:`CDCombined`,
:class:`V2VObject`, :class:`AccHuman`, :class:`AccObject`) keep a plain sum and frame count and
return the same numbers one at a time.
"""

from __future__ import annotations

import json
import math
from typing import Any, ClassVar

import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from .alignment import Protocol
from .chamfer import Backend
from .config import MetricsConfig
from .gt_cache import GroundTruthCache
from .sequence import METRIC_KEYS, Sampling, SequenceErrors, check_options, evaluate_sequence

_K = len(METRIC_KEYS)
# record layout: [payload length, frames, sums (K), counts (K), payload codes...]
_HEADER = 2 + 2 * _K


def _encode(err: SequenceErrors, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    payload = list(json.dumps([err.name, err.category]).encode("utf-8"))
    values = [float(len(payload)), float(err.num_frames)]
    values += [err.sums.get(k, 0.0) for k in METRIC_KEYS] + [err.counts.get(k, 0.0) for k in METRIC_KEYS]
    return torch.tensor(values + payload, dtype=dtype, device=device)


def _decode(flat: torch.Tensor) -> list[SequenceErrors]:
    values = flat.detach().double().cpu().tolist()
    out, i = [], 0
    while i < len(values):
        n = int(values[i])
        sums = dict(zip(METRIC_KEYS, values[i + 2 : i + 2 + _K]))
        counts = dict(zip(METRIC_KEYS, values[i + 2 + _K : i + _HEADER]))
        name, category = json.loads(bytes(int(c) for c in values[i + _HEADER : i + _HEADER + n]).decode("utf-8"))
        out.append(SequenceErrors(name, category, int(values[i + 1]), sums, counts))
        i += _HEADER + n
    return out


def _weighted(records: list[SequenceErrors]) -> dict[str, float]:
    """Frame-weighted averages over ``records`` (summed in the given order); NaN when undefined."""
    out = {}
    for k in METRIC_KEYS:
        total = math.fsum(r.sums[k] for r in records)
        frames = math.fsum(r.counts[k] for r in records)
        out[k] = total / frames if frames > 0 else float("nan")
    return out


def _or_none(x: float) -> float | None:
    return None if math.isnan(x) else x


class _SequenceMetric(Metric):
    """Shared options of the sequence-level metrics; ``update`` takes one whole sequence."""

    full_state_update: ClassVar[bool] = False
    is_differentiable: ClassVar[bool] = False
    higher_is_better: ClassVar[bool] = False

    def __init__(
        self,
        protocol: Protocol = "first_frame",
        num_samples: int = 10_000,
        window: int = 300,
        seed: int = 0,
        sampling: Sampling = "independent",
        backend: Backend = "auto",
        gt_cache_mb: float = 1024.0,
        **kwargs: Any,
    ):
        super().__init__(**kwargs)
        check_options(protocol, window, num_samples, sampling)
        # every validation scores the same ground truth: its samples and kd-trees are kept (0: off)
        self.gt_cache = GroundTruthCache(int(gt_cache_mb * 2**20)) if gt_cache_mb > 0 else None
        self.options = {
            "protocol": protocol,
            "num_samples": num_samples,
            "window": window,
            "seed": seed,
            "sampling": sampling,
            "backend": backend,
        }

    @classmethod
    def from_config(cls, cfg: MetricsConfig, **kwargs: Any) -> _SequenceMetric:
        """Build from the recipe's ``eval:`` section (``kwargs``: torchmetrics options, backend)."""
        return cls(cfg.protocol, cfg.num_samples, cfg.window, cfg.seed, cfg.sampling, **kwargs)


class HOIMetrics(_SequenceMetric):
    """CD_h, CD_o, CD_c, V2V (cm) and Acc_h, Acc_o (cm/frame^2), frame-weighted over sequences.

    Args:
        protocol, num_samples, window, seed, sampling: see :class:`~tho.metrics.MetricsConfig`.
        backend: nearest-neighbour backend, ``auto`` (KD-tree on CPU, brute force on GPU).
        gt_cache_mb: memory for the ground truth's surface samples and kd-trees, kept from one
            evaluation of a sequence to the next (:mod:`tho.metrics.gt_cache`; 0 turns it off).
        **kwargs: torchmetrics ``Metric`` options (``process_group``, ``sync_on_compute``, ...).

    ``update(pred_h, gt_h, faces_h, pred_o, gt_o, faces_o, seq_name, category)`` takes one whole
    sequence: vertices ``[T, V, 3]`` in metres, faces ``[F, 3]``. ``compute()`` returns
    ``{cd_h, cd_o, cd_c, v2v, acc_h, acc_o}`` as floats (NaN where no frame defines a metric);
    :meth:`per_sequence` and :meth:`per_category` return table rows. Under DDP all three are
    collective: call them on every rank.
    """

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.add_state("records", default=[], dist_reduce_fx="cat")

    def update(
        self,
        pred_h: torch.Tensor,
        gt_h: torch.Tensor,
        faces_h: torch.Tensor,
        pred_o: torch.Tensor,
        gt_o: torch.Tensor,
        faces_o: torch.Tensor,
        seq_name: str,
        category: str = "",
    ) -> None:
        """Score one whole sequence (see :func:`tho.metrics.evaluate_sequence`)."""
        if self.dtype not in (torch.float32, torch.float64):
            raise RuntimeError(f"HOIMetrics keeps frame counts and names in float states: float32/64, not {self.dtype}")
        err = evaluate_sequence(
            pred_h, gt_h, faces_h, pred_o, gt_o, faces_o, seq_name=seq_name, category=category,
            gt_cache=self.gt_cache, **self.options,
        )
        # a float state in the metric's dtype: torchmetrics pads an empty rank with that dtype
        self.records.append(_encode(err, self.dtype, self.device))

    def _sequences(self) -> list[SequenceErrors]:
        """Records of all sequences (all ranks once synced), sorted by name; duplicates raise."""
        state = self.records
        if isinstance(state, list) and not state:
            return []
        records = sorted(_decode(dim_zero_cat(state)), key=lambda r: r.name)
        for a, b in zip(records, records[1:]):
            if a.name == b.name:
                raise RuntimeError(
                    f"sequence {a.name!r} was evaluated more than once; each test sequence must reach exactly "
                    "one update (under DDP shard with tho.data.sharding.SequenceShardSampler: "
                    "DistributedSampler pads ranks with duplicates)"
                )
        return records

    def compute(self) -> dict[str, float]:
        return _weighted(self._sequences())

    def _synced_sequences(self) -> list[SequenceErrors]:
        with self.sync_context():
            return self._sequences()

    def per_sequence(self) -> list[dict[str, Any]]:
        """One row per sequence, sorted by name: ``sequence, category, frames`` and the metrics
        (None where undefined, e.g. Acc of a sequence shorter than 3 frames)."""
        rows = []
        for r in self._synced_sequences():
            rows.append(
                {"sequence": r.name, "category": r.category, "frames": r.num_frames}
                | {k: _or_none(r.mean(k)) for k in METRIC_KEYS}
            )
        return rows

    def per_category(self) -> list[dict[str, Any]]:
        """One row per object category, sorted: ``category, sequences, frames`` and the
        frame-weighted metrics of its sequences."""
        groups: dict[str, list[SequenceErrors]] = {}
        for r in self._synced_sequences():
            groups.setdefault(r.category, []).append(r)
        rows = []
        for cat in sorted(groups):
            seqs = groups[cat]
            rows.append(
                {"category": cat, "sequences": len(seqs), "frames": sum(r.num_frames for r in seqs)}
                | {k: _or_none(v) for k, v in _weighted(seqs).items()}
            )
        return rows


class _SingleHOIMetric(_SequenceMetric):
    """One metric of :class:`HOIMetrics` as a plain sum / frame-count metric."""

    key: ClassVar[str]

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("frames", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(
        self,
        pred_h: torch.Tensor,
        gt_h: torch.Tensor,
        faces_h: torch.Tensor,
        pred_o: torch.Tensor,
        gt_o: torch.Tensor,
        faces_o: torch.Tensor,
        seq_name: str,
        category: str = "",
    ) -> None:
        """Score one whole sequence; the alignment always uses both meshes, hence both inputs."""
        err = evaluate_sequence(
            pred_h, gt_h, faces_h, pred_o, gt_o, faces_o,
            seq_name=seq_name, category=category, keys=(self.key,), gt_cache=self.gt_cache, **self.options,
        )
        self.total += err.sums[self.key]
        self.frames += err.counts[self.key]

    def compute(self) -> torch.Tensor:
        return self.total / self.frames if self.frames > 0 else torch.tensor(float("nan"), dtype=torch.float64)


class CDHuman(_SingleHOIMetric):
    """CD_h: Chamfer distance of the human mesh (cm)."""

    key = "cd_h"


class CDObject(_SingleHOIMetric):
    """CD_o: Chamfer distance of the object mesh (cm)."""

    key = "cd_o"


class CDCombined(_SingleHOIMetric):
    """CD_c: Chamfer distance of the combined human + object samples (cm)."""

    key = "cd_c"


class V2VObject(_SingleHOIMetric):
    """V2V: mean distance between corresponding object vertices (cm)."""

    key = "v2v"


class AccHuman(_SingleHOIMetric):
    """Acc_h: acceleration error of the human vertices (cm/frame^2)."""

    key = "acc_h"


class AccObject(_SingleHOIMetric):
    """Acc_o: acceleration error of the object vertices (cm/frame^2)."""

    key = "acc_o"
