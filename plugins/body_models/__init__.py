"""Built-in body models: ``smpl``, ``smplh`` (BEHAVE) and ``smplx`` (InterCap, GVHMR); importing registers them."""

from . import smpl, smplh, smplx  # noqa: F401
