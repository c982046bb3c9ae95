"""The 20 BEHAVE object categories (Bhatnagar et al. 2022).

Templates are the simplified registration meshes of the release, relative to the BEHAVE root
(``objects/<o>/<o>_f1000.ply``; the two chairs and the square table are finer, the monitor is
the closed one). BEHAVE's object poses refer to these meshes centred at their vertex mean.
Symmetry is marked where it is plain from the object: the two balls are spheres; the trash bin,
the stool and the plastic container are axially symmetric (axis estimated from the template).
"""

from __future__ import annotations

from tho.data.objects import define_category

SPECIAL_TEMPLATES = {
    "chairblack": "objects/chairblack/chairblack_f2500.ply",
    "chairwood": "objects/chairwood/chairwood_f2500.ply",
    "tablesquare": "objects/tablesquare/tablesquare_f2000.ply",
    "monitor": "objects/monitor/monitor_closed_f1000.ply",
}
SYMMETRY = {
    "basketball": "sphere",
    "yogaball": "sphere",
    "trashbin": "axial",
    "stool": "axial",
    "plasticcontainer": "axial",
}
CATEGORIES = (
    "backpack",
    "basketball",
    "boxlarge",
    "boxlong",
    "boxmedium",
    "boxsmall",
    "boxtiny",
    "chairblack",
    "chairwood",
    "keyboard",
    "monitor",
    "plasticcontainer",
    "stool",
    "suitcase",
    "tablesmall",
    "tablesquare",
    "toolbox",
    "trashbin",
    "yogaball",
    "yogamat",
)

for _name in CATEGORIES:
    define_category(
        _name,
        SPECIAL_TEMPLATES.get(_name, f"objects/{_name}/{_name}_f1000.ply"),
        symmetry=SYMMETRY.get(_name, "none"),
        module=__name__,
    )
