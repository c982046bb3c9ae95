"""Options of the built-in spatial blocks (a light module: no torch, read by `tho config`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SCATConfig:
    heads: int = 8
    ffn_ratio: float = 4.0
    dropout: float = 0.0


@dataclass
class NoSpatialConfig:
    """No options."""
