"""Built-in human priors (paper Sec. 3.1): ``gvhmr`` (GVHMR results) and ``oracle`` (noisy ground truth)."""

from . import gvhmr, oracle  # noqa: F401
