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
# what `tho plugins list object` says of each (BEHAVE's own object names, spelled out)
DESCRIPTIONS = {
    "backpack": "a backpack",
    "basketball": "a basketball (sphere)",
    "boxlarge": "a large cardboard box",
    "boxlong": "a long cardboard box",
    "boxmedium": "a medium cardboard box",
    "boxsmall": "a small cardboard box",
    "boxtiny": "a tiny cardboard box",
    "chairblack": "a black office chair",
    "chairwood": "a wooden chair",
    "keyboard": "a computer keyboard",
    "monitor": "a computer monitor",
    "plasticcontainer": "a plastic storage container (axial)",
    "stool": "a stool (axial)",
    "suitcase": "a suitcase",
    "tablesmall": "a small table",
    "tablesquare": "a square table",
    "toolbox": "a toolbox",
    "trashbin": "a trash bin (axial)",
    "yogaball": "a yoga ball (sphere)",
    "yogamat": "a rolled yoga mat",
}

for _name in CATEGORIES:
    _template = SPECIAL_TEMPLATES.get(_name, f"objects/{_name}/{_name}_f1000.ply")
    define_category(
        _name,
        _template,
        symmetry=SYMMETRY.get(_name, "none"),
        module=__name__,
        description=f"BEHAVE: {DESCRIPTIONS[_name]}; template {_template}",
    )
