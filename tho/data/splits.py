"""Train/test split files, in the two formats of the field (docs/datasets.md, BEHAVE "Split").

- ``{"train": [...], "test": [...]}`` (BEHAVE's ``split.json``, the synthetic world's);
- ``{"seqs": [...]}`` (VisTracker's ``behave-test-30fps.json``): the listed sequences are the test
  split and every other available sequence is for training.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional


@dataclass(frozen=True)
class Split:
    """Sequence names per split; ``train is None`` means "all available sequences not in test"."""

    test: tuple[str, ...]
    train: Optional[tuple[str, ...]]
    path: str

    def names(self, split: str, available: list[str]) -> list[str]:
        """The names of ``split`` ("train" or "test"), given the dataset's ``available`` names."""
        if split == "test":
            return list(self.test)
        if split != "train":
            raise ValueError(f"unknown split {split!r}; expected 'train' or 'test'")
        if self.train is not None:
            return list(self.train)
        held_out = set(self.test)
        return [n for n in available if n not in held_out]


def read_split(path: str | Path) -> Split:
    """Read a split file; errors name the file and the expected formats."""
    path = Path(path)
    formats = 'a JSON object {"train": [...], "test": [...]} or {"seqs": [...]} (the test sequences)'
    if not path.is_file():
        raise FileNotFoundError(f"split file not found: {path}. Expected {formats}.")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"split file {path} is not valid JSON ({exc}); expected {formats}") from None
    if not isinstance(data, dict):
        raise ValueError(f"split file {path} must hold {formats}, got a {type(data).__name__}")

    def names(key: str) -> tuple[str, ...]:
        value = data[key]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"split file {path}: {key!r} must be a list of sequence names")
        return tuple(value)

    if "test" in data or "train" in data:
        missing = [k for k in ("train", "test") if k not in data]
        if missing:
            raise ValueError(f"split file {path} has no {missing[0]!r} list; expected {formats}")
        train, test = names("train"), names("test")
        both = sorted(set(train) & set(test))
        if both:
            raise ValueError(f"split file {path}: {len(both)} sequences are in both train and test, e.g. {both[0]}")
        return Split(test=test, train=train, path=str(path))
    if "seqs" in data:
        return Split(test=names("seqs"), train=None, path=str(path))
    raise ValueError(f"split file {path} has keys {sorted(data)}; expected {formats}")
