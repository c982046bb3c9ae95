"""Whole-sequence sharding: every sequence on exactly one rank, no padding, no duplicates."""

from __future__ import annotations

import pytest
from torch.utils.data import DataLoader, DistributedSampler

from tho.data.sharding import SequenceShardSampler, shard_indices


@pytest.mark.parametrize("num_items,world", [(10, 3), (2, 4), (7, 1), (0, 2)])
def test_round_robin_partitions_without_padding(num_items, world):
    shards = [list(SequenceShardSampler(range(num_items), num_replicas=world, rank=r)) for r in range(world)]
    assert shards[0] == list(range(0, num_items, world))
    flat = [i for s in shards for i in s]
    assert sorted(flat) == list(range(num_items))  # each exactly once
    assert [len(SequenceShardSampler(range(num_items), num_replicas=world, rank=r)) for r in range(world)] == [
        len(s) for s in shards
    ]


def test_balanced_by_frames():
    lengths = [900, 100, 120, 880, 300, 310, 50]
    shards = [shard_indices(len(lengths), 2, r, lengths) for r in range(2)]
    assert sorted(shards[0] + shards[1]) == list(range(len(lengths)))
    loads = [sum(lengths[i] for i in s) for s in shards]
    assert abs(loads[0] - loads[1]) <= max(lengths) // 4  # round-robin would give 1660 vs 1000
    assert all(s == sorted(s) for s in shards)  # evaluation order within a rank stays ascending
    with pytest.raises(ValueError, match="lengths has 2 entries"):
        SequenceShardSampler(range(3), lengths=[1, 2])


def test_defaults_without_process_group_and_bad_rank():
    sampler = SequenceShardSampler(range(4))
    assert list(sampler) == [0, 1, 2, 3]
    assert isinstance(sampler, DistributedSampler)  # Lightning leaves it in place instead of wrapping it
    assert list(DataLoader(list("abcd"), batch_size=None, sampler=sampler)) == ["a", "b", "c", "d"]
    with pytest.raises(ValueError, match="invalid rank 2 for 2 replicas"):
        SequenceShardSampler(range(4), num_replicas=2, rank=2)
