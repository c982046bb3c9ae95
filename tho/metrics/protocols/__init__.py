"""Named, versioned evaluation protocols: the numbers of THO, VisTracker, CHORE and CARI4D from
the same predictions (``eval.protocol``, ``tho test --protocols``).

Each protocol is defined once, in its own module, with the peer file it follows:

========== ===================================================================================
tho        the paper: first-frame similarity fit on human + object vertices (:mod:`.tho`)
window     one fit per ``[kW, (k+1)W)`` window, as VisTracker's paper describes it (:mod:`.window`)
vistracker VisTracker's code: seams one frame early, male SMPL-H for all (:mod:`.vistracker`)
chore      CHORE's per-frame fit (:mod:`.chore`)
cari4d     CARI4D's code: human-only first-frame fit with reflection, GT-diameter normalisation,
           8,196 samples (object shared), Acc on translations (:mod:`.cari4d`)
========== ===================================================================================

``first_frame`` and ``per_frame`` (the earlier names) are aliases of ``tho`` and ``chore``.
"""

from __future__ import annotations

from typing import Iterable

from .base import HOISequence, Protocol, Source
from .cari4d import CARI4DProtocol
from .chore import CHOREProtocol
from .tho import THOProtocol
from .vistracker import VisTrackerProtocol
from .window import WindowProtocol

PROTOCOLS: dict[str, Protocol] = {
    p.name: p for p in (THOProtocol(), VisTrackerProtocol(), WindowProtocol(), CHOREProtocol(), CARI4DProtocol())
}
ALIASES: dict[str, str] = {"first_frame": "tho", "per_frame": "chore"}
PROTOCOL_NAMES: tuple[str, ...] = tuple(PROTOCOLS) + tuple(ALIASES)


def get_protocol(name: str) -> Protocol:
    """The protocol called ``name`` (or an alias); ``ValueError`` naming the valid ones."""
    key = ALIASES.get(name, name)
    if key not in PROTOCOLS:
        raise ValueError(
            f"unknown evaluation protocol {name!r}; choose one of {', '.join(PROTOCOLS)} "
            f"(aliases: {', '.join(f'{a}={b}' for a, b in ALIASES.items())})"
        )
    return PROTOCOLS[key]


def resolve_protocols(spec: str | Iterable[str], primary: str | None = None) -> list[Protocol]:
    """``"all"``, ``"tho,cari4d"`` or a list -> protocols, ``primary`` first, no duplicates."""
    if isinstance(spec, str):
        names = list(PROTOCOLS) if spec.strip() == "all" else [s.strip() for s in spec.split(",") if s.strip()]
    else:
        names = [str(s) for s in spec]
        if "all" in names:
            names = list(PROTOCOLS)
    if primary is not None:
        names = [primary, *names]
    out: list[Protocol] = []
    for n in names:
        p = get_protocol(n)
        if p not in out:
            out.append(p)
    if not out:
        raise ValueError("no evaluation protocol given; use 'all' or a comma-separated list of " + ", ".join(PROTOCOLS))
    return out


__all__ = [
    "ALIASES",
    "PROTOCOLS",
    "PROTOCOL_NAMES",
    "CARI4DProtocol",
    "CHOREProtocol",
    "HOISequence",
    "Protocol",
    "Source",
    "THOProtocol",
    "VisTrackerProtocol",
    "WindowProtocol",
    "get_protocol",
    "resolve_protocols",
]
