"""THO: real-time 4D human-object interaction reconstruction (the core; knows no concrete plugin)."""

__version__ = "0.1.0"
