"""Built-in object categories: the 20 of BEHAVE and the 10 of InterCap (importing registers them)."""

from . import behave, intercap  # noqa: F401
