"""Built-in datamodules: ``behave``, ``intercap`` and ``synthetic`` (read by the ``behave`` reader)."""

from . import behave, intercap, synthetic  # noqa: F401
