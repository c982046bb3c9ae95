"""Built-in temporal blocks (importing this package registers them).

- ``rope_local``: TIAT, RoPE over time + local attention mask (paper Sec. 3.4).
- ``ape_sliding``: absolute positional embedding + sliding windows ("w/o RoPE", Table 3).
- ``none``: identity ("w/o TIAT", Table 3).
"""

from . import ape_sliding, identity, rope_local  # noqa: F401
