"""Shared layers of THO's networks: MLP/FFN, rotary embedding, (local) multi-head attention,
bilinear point sampling."""

from .attention import MultiHeadAttention
from .banded import local_attention
from .bilinear import bilinear_sample, map_as_tokens, tokens_as_map
from .mlp import MLP
from .rope import RotaryEmbedding, apply_rotary
from .transformer import TransformerLayer

__all__ = [
    "MLP",
    "MultiHeadAttention",
    "RotaryEmbedding",
    "TransformerLayer",
    "apply_rotary",
    "bilinear_sample",
    "local_attention",
    "map_as_tokens",
    "tokens_as_map",
]
