"""THO's built-in plugins, installed as the import package ``tho_plugins``.

They register through the ``tho.plugins`` entry point exactly as a third-party package would:
importing this package imports every sub-package, and each module registers its plugins with
``tho.registry.register``. The core (``tho``) never imports this package directly.
"""

from . import backbones, body_models, datamodules, human_priors, objects, spatial, temporal  # noqa: F401
