"""Built-in backbones (importing this package registers them).

- ``dinov3``: frozen DINOv3 ViT (ViT-L/16 by default, the paper's), weights from a local path.
- ``standin_vit``: a small ViT with the same output contract, for CPU work.
"""

from . import dinov3, standin_vit  # noqa: F401
