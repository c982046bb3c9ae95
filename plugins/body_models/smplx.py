"""SMPL-X (Pavlakos et al. 2019): 55 joints, 10475 vertices.

InterCap's fits and GVHMR's outputs are SMPL-X (docs/datasets.md). Model files:
https://smpl-x.is.tue.mpg.de; layouts under ``model_dir``: ``smplx/SMPLX_{NEUTRAL,MALE,FEMALE}
.npz|pkl`` (smplx library) or ``smplx/<gender>/model.npz``. THO drives the 21 body joints and
the 30 finger joints with full rotations (InterCap's hand PCA is decoded by its datamodule); jaw,
eyes and expression stay at zero.
"""

from __future__ import annotations


from tho.body_model import BodyModel, load_gendered

from .config import SMPLXConfig  # noqa: F401 -- light module (tho plugins list / tho config)


class SMPLX(BodyModel):
    """SMPL-X body: root, 21 body joints, jaw and two eyes (at rest), then 15 + 15 finger joints."""

    def __init__(self, cfg: SMPLXConfig):
        super().__init__(load_gendered(cfg.model_dir, "smplx", cfg.genders), model_type="smplx", num_betas=cfg.num_betas)
