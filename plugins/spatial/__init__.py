"""Built-in spatial blocks (importing this package registers them).

- ``scat``: SCAT, object self-attention (OR) then object->human cross-attention (HI), Sec. 3.3.
- ``or_only``: OR only ("w/ OR", Table 2).
- ``none``: identity ("w/o SCAT", Table 2).
"""

from . import identity, scat  # noqa: F401
