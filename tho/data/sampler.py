"""Random clip windows for training (paper Sec. 4.2: clips of L = 64 frames).

Each epoch draws ``num_clips`` windows ``(sequence, start, length)``: the sequence with
probability proportional to its length (every frame equally likely to be trained on), the start
uniformly; sequences shorter than the clip give one whole-sequence window (padded by
:func:`tho.data.collate`). The draw depends only on ``(seed, epoch)``; under DDP every rank draws
the same list and keeps its own share, so ranks never repeat each other's clips.
"""

from __future__ import annotations

from typing import Iterator, Sequence

import numpy as np
import torch


class RandomClipSampler(torch.utils.data.Sampler):
    def __init__(
        self,
        lengths: Sequence[int],
        clip_len: int,
        num_clips: int,
        *,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
    ):
        if not lengths or min(lengths) < 1:
            raise ValueError("RandomClipSampler needs at least one non-empty sequence")
        if clip_len < 1 or num_clips < world_size:
            raise ValueError(f"need clip_len >= 1 and num_clips >= world_size, got {clip_len}, {num_clips}")
        self.lengths = np.asarray(lengths, dtype=np.int64)
        self.clip_len = clip_len
        self.num_clips = num_clips
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.num_clips // self.world_size

    def __iter__(self) -> Iterator[tuple[int, int, int]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        self.epoch += 1  # a fresh draw next time even if nobody calls set_epoch
        total = len(self) * self.world_size
        seqs = rng.choice(len(self.lengths), size=total, p=self.lengths / self.lengths.sum())
        spans = np.maximum(self.lengths[seqs] - self.clip_len, 0)
        starts = rng.integers(0, spans + 1)
        clip = np.minimum(self.lengths[seqs], self.clip_len)
        for i in range(self.rank, total, self.world_size):
            yield int(seqs[i]), int(starts[i]), int(clip[i])
