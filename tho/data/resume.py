"""Exact mid-epoch resumption of training.

Lightning restores the optimiser, schedulers and loop counters from a mid-epoch checkpoint, but
a plain DataLoader restarts its epoch from the first batch. :class:`SkippableBatchSampler` can
skip the batches the interrupted run already consumed, so that -- the clip order of an epoch
being a function of (seed, epoch) alone (:class:`~tho.data.sampler.RandomClipSampler`) -- a
resumed run sees exactly the batches the uninterrupted run would have seen.
:class:`ResumeDataPosition` (a callback) sets the skip when a fit restarts mid-epoch.
"""

from __future__ import annotations

import os
from typing import Iterator

import lightning as L
from torch.utils.data import BatchSampler


class SkippableBatchSampler(BatchSampler):
    """A BatchSampler whose next epoch can start ``skip`` batches in (indices are never loaded)."""

    skip: int = 0

    def __iter__(self) -> Iterator[list]:
        skip, self.skip = self.skip, 0
        for i, batch in enumerate(super().__iter__()):
            if i >= skip:
                yield batch


class ResumeDataPosition(L.Callback):
    """On a mid-epoch restart, skip the training batches the checkpointed run had completed."""

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # a checkpoint written in on_train_batch_end counts its batch as processed, not completed
        progress = trainer.fit_loop.epoch_loop.batch_progress.current
        done = max(progress.processed, progress.completed)
        if os.environ.get("THO_DEBUG_RESUME"):
            print(f"[tho] resume: {done} of {trainer.num_training_batches} batches done in epoch {trainer.current_epoch}")
        total = trainer.num_training_batches
        if not 0 < done < total:
            return
        loaders = trainer.train_dataloader
        loaders = loaders if isinstance(loaders, (list, tuple)) else [loaders]
        for dl in loaders:
            bs = getattr(dl, "batch_sampler", None)
            if isinstance(bs, SkippableBatchSampler):
                bs.skip = done
