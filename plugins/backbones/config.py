"""Options of the built-in backbones (a light module: no torch, read by `tho config`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass
class DINOv3Config:
    checkpoint: str = ""  # transformers folder, timm file or Meta .pth (see dinov3_weights)
    variant: Literal["vits16", "vits16plus", "vitb16", "vitl16", "vith16plus"] = "vitl16"
    random_init: bool = False  # no weights, same speed: for benchmarks only
    precision: Literal["fp32", "bf16", "fp16"] = "fp32"  # ViT compute dtype, also that of the features
    normalization: Literal["auto", "imagenet", "sat493m"] = "auto"  # input mean / std (see the module doc)


@dataclass
class StandinViTConfig:
    patch_size: int = 16
    width: int = 128
    depth: int = 4
    heads: int = 4
    ffn_ratio: float = 4.0
    frozen: bool = False
    checkpoint: str = ""  # a `tho pretrain` weights file; "" = own initialisation
