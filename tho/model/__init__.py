"""THONet and its core parts: vertex encoder, global motion tokenizer, heads, token sampling.

The swappable parts (backbones, spatial and temporal blocks) are plugins in ``tho_plugins``.
"""

from .encoder import EncodedFrame, VertexEncoder, VertexEncoderConfig, sample_features
from .heads import HeadsConfig, HumanHead, ObjectHead
from .object_init import ObjectInitializer, masked_average_pool
from .thonet import THONet, THONetConfig, build_thonet, validate_model_config
from .token_sampling import farthest_point_sampling, human_token_indices
from .tokenizer import GlobalMotionTokenizer, TokenizerConfig, global_context

__all__ = [
    "EncodedFrame",
    "GlobalMotionTokenizer",
    "HeadsConfig",
    "HumanHead",
    "ObjectHead",
    "ObjectInitializer",
    "THONet",
    "THONetConfig",
    "TokenizerConfig",
    "VertexEncoder",
    "VertexEncoderConfig",
    "build_thonet",
    "farthest_point_sampling",
    "global_context",
    "human_token_indices",
    "masked_average_pool",
    "sample_features",
    "validate_model_config",
]
