"""Pretraining a stand-in backbone on the synthetic world (``tho pretrain``); see :mod:`.train`."""

from .train import PretrainConfig, load_pretrained, pretrain_backbone

__all__ = ["PretrainConfig", "load_pretrained", "pretrain_backbone"]
