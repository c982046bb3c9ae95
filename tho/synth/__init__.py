"""THO's synthetic world: a deterministic BEHAVE-layout dataset that needs no licensed files.

``generate_world(out, ...)`` writes it, ``ensure_world(out, ...)`` reuses a matching one (see
:mod:`tho.synth.world` for the layout). Generation is split by idea: ``body`` (the procedural
SMPL-H body), ``objects`` (templates, grasps, textures), ``motion`` (the interactions),
``render`` (cameras, room, frames), ``gvhmr`` (the noisy human prior), ``sequence`` (one
sequence), ``writer`` (byte-deterministic files), ``world`` (layout, caching, parallelism).
"""

from .world import ensure_world, generate_world, read_manifest

__all__ = ["ensure_world", "generate_world", "read_manifest"]
