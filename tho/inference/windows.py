"""Which input frames a temporal block's outputs depend on: the exactness argument of
sequence-level inference (chunked and streaming, :mod:`.streaming`).

THO's per-frame stage (backbone, vertex encoder, SCAT, tokenizer; paper Sec. 3.2-3.4) treats
every frame alone, so only the temporal block couples frames. Two kinds of block are covered:

- *Translation-invariant* blocks (TIAT ``rope_local``, ``none``, any block that meets the
  contract of docs/ARCHITECTURE.md): with ``K`` layers of window ``L`` an output at ``t``
  depends only on the inputs in ``[t - R, t + R]``, ``R = K (L - 1) = receptive_field``, and
  not on where the sequence starts. Outputs ``[a, b)`` are therefore exactly those of the block
  run on the inputs ``[a - R, b + R)`` (clipped to the sequence).
- *Sliding-window* blocks (``ape_sliding``, recognised by their ``window_starts(T)`` method):
  the sequence is cut into windows of ``W`` frames on a fixed grid, each window is encoded
  alone with absolute positions ``0 .. W - 1``, and a frame takes the output of the window whose
  centre is nearest. That window contains the frame, so the outputs ``[a, b)`` are exactly those
  of the block run on the frames from the first to the last grid window meeting ``[a, b)``: the
  grid seen from there is the same grid. Only the last window (ending at the last frame) depends
  on the sequence length, so a frame is final once ``W = R + 1`` later frames exist or the
  sequence has ended.

:func:`full_lookahead` is the number of later frames after which an output can no longer change
(``R``, or ``R + 1`` for sliding windows); :func:`input_span` the input range to run on.
"""

from __future__ import annotations

from torch import nn


def receptive_field(temporal: nn.Module) -> int:
    """``R``: how many frames to either side a temporal block's output may depend on."""
    R = getattr(temporal, "receptive_field", None)
    if not isinstance(R, int) or R < 0:
        raise TypeError(
            f"temporal block {type(temporal).__name__} has no integer receptive_field >= 0 (got {R!r}); "
            "every temporal plugin must set it (docs/ARCHITECTURE.md, 'temporal')"
        )
    return R


def is_sliding(temporal: nn.Module) -> bool:
    """True for blocks that encode a fixed grid of windows (they expose ``window_starts(T)``)."""
    return callable(getattr(temporal, "window_starts", None))


def full_lookahead(temporal: nn.Module) -> int:
    """Later frames needed before an output is final: ``R`` (``R + 1`` for sliding windows)."""
    return receptive_field(temporal) + int(is_sliding(temporal))


def input_span(temporal: nn.Module, start: int, stop: int, known: int) -> tuple[int, int]:
    """Input frames ``[first, last)`` from which ``temporal`` gives exactly its outputs
    ``[start, stop)`` of the whole sequence.

    ``known`` frames of the sequence exist so far: either all of it (the stream has ended), or
    at least ``stop + full_lookahead(temporal)`` of them.
    """
    if not 0 <= start < stop <= known:
        raise ValueError(f"output frames [{start}, {stop}) must lie within the {known} known frames")
    R = receptive_field(temporal)
    if not is_sliding(temporal):
        return max(0, start - R), min(known, stop + R)
    W = int(temporal.window)
    if known <= W:  # the block encodes such a sequence as one window
        return 0, known
    # grid windows meeting [start, stop); a grid computed for `known` frames agrees with the true
    # one there, since its extra last window starts at known - W >= stop (see the module docstring)
    starts = [s for s in temporal.window_starts(known) if s + W > start and s < stop]
    return starts[0], starts[-1] + W
