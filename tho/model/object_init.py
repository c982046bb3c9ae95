"""Object initialisation of the 3D Vertex Encoder (paper Sec. 3.2, first paragraph).

Masked average pooling of the feature map under the object mask gathers the object's evidence
into one vector; an MLP regresses from it the object's rotation ``R0`` (6-D) and translation
``T0`` relative to the human, i.e. in the frame of the prior's pelvis. Applying them "alongside
the human-to-world transformation" puts the centred template in the world (= camera) frame::

    V_world = R_pelvis (R0 V + T0) + p_pelvis    ->    R_init = R_pelvis R0,
                                                      T_init = R_pelvis T0 + p_pelvis

with ``R_pelvis`` the prior's global orientation and ``p_pelvis`` its pelvis joint. Expressing
the initialisation relative to the body makes it a local, crop-level quantity (the same grasp
looks the same wherever the person stands), which is what the interaction-centric crop sees.

The last layer of the MLP is zero-initialised, so an untrained initialiser puts the object at
the pelvis with the pelvis' orientation (a finite, body-anchored start); the features sampled at
the initial object points then steer the first updates.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from tho.geometry import rot6d_to_matrix
from tho.nn import MLP

IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)  # tho.geometry.matrix_to_rot6d(I)


def masked_average_pool(feats: torch.Tensor, mask: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Mean of ``feats [N, C, h, w]`` weighted by ``mask [N, 1, H, W]`` in [0, 1] -> ``[N, C]``.

    The mask is area-downsampled to the feature grid (each cell weighs by the fraction of its
    pixels on the object). A frame with an empty mask (object out of view) pools to zeros.
    """
    w = F.adaptive_avg_pool2d(mask.to(feats.dtype), feats.shape[-2:])  # [N, 1, h, w]
    # a batched mat-vec instead of feats * w then a sum: no [N, C, h, w] temporary
    num = torch.bmm(feats.flatten(2), w.flatten(2).transpose(1, 2))[..., 0]  # [N, C]
    return num / w.sum(dim=(2, 3)).clamp(min=eps)


class ObjectInitializer(nn.Module):
    """Pooled object feature -> MLP -> ``(R_init [N, 3, 3], T_init [N, 3])`` in the world frame."""

    def __init__(self, feat_dim: int, hidden: int, layers: int = 2):
        super().__init__()
        self.mlp = MLP(feat_dim, hidden, 9, layers=layers, zero_init_last=True)
        self.register_buffer("identity_6d", torch.tensor(IDENTITY_6D), persistent=False)

    def forward(
        self, feats: torch.Tensor, obj_mask: torch.Tensor, R_pelvis: torch.Tensor, p_pelvis: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``feats [N, C, h, w]``, ``obj_mask [N, 1, S, S]``, ``R_pelvis [N, 3, 3]``, ``p_pelvis [N, 3]``."""
        out = self.mlp(masked_average_pool(feats, obj_mask))  # [N, 9]
        R0 = rot6d_to_matrix(self.identity_6d + out[:, :6])
        T0 = out[:, 6:]
        return R_pelvis @ R0, (R_pelvis @ T0[..., None])[..., 0] + p_pelvis
