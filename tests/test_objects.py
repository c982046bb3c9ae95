"""Object categories and templates: built-ins, centring, token points, new categories."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from tho import registry
from tho.data import ObjectTemplate, define_category, farthest_point_sampling
from tho.data.objects import symmetry_axis_of


def test_builtin_categories():
    names = {e.name for e in registry.list_plugins("object")}
    behave = {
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
    }
    assert behave <= names
    assert len([n for n in names if n.startswith("intercap_")]) == 10
    chair = registry.build("object", {"name": "chairwood"})
    assert chair.template_path == "objects/chairwood/chairwood_f2500.ply"
    assert registry.build("object", "monitor").template_path == "objects/monitor/monitor_closed_f1000.ply"
    assert registry.build("object", "yogaball").symmetry == "sphere"
    assert registry.build("object", "trashbin").symmetry == "axial"
    assert registry.build("object", "intercap_bottle").template_path == "objs/08.ply"
    over = registry.build("object", {"name": "boxlarge", "scale": 0.001, "template": "mine.ply"})
    assert (over.scale, over.template_path) == (0.001, "mine.ply")
    with pytest.raises(registry.ConfigError, match="templat"):
        registry.build("object", {"name": "boxlarge", "templat": "x"})


def test_farthest_point_sampling_spreads_and_is_deterministic():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (2000, 3))
    a = farthest_point_sampling(pts, 32)
    assert np.array_equal(a, farthest_point_sampling(pts, 32)) and len(set(a)) == 32
    chosen_gap = cKDTree(pts[a]).query(pts)[0].max()  # covering radius
    random_gap = cKDTree(pts[rng.choice(2000, 32, replace=False)]).query(pts)[0].max()
    assert chosen_gap < random_gap
    # every chosen point is the farthest from the earlier ones
    d = cKDTree(pts[a[:10]]).query(pts[a[10]])[0]
    assert d == pytest.approx(cKDTree(pts[a[:10]]).query(pts)[0].max())


def test_template_is_centred_and_tokens_lie_on_the_surface(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.2)
    mesh.vertices += [1.0, 2.0, 3.0]
    path = tmp_path / "ball.ply"
    mesh.export(path)
    t = ObjectTemplate.load(path, num_points=16, name="ball", scale=0.5)
    np.testing.assert_allclose(t.verts.mean(0), 0, atol=1e-6)
    np.testing.assert_allclose(t.offset, [0.5, 1.0, 1.5], atol=1e-6)
    np.testing.assert_allclose(t.verts + t.offset, mesh.vertices * 0.5, atol=1e-6)  # vertex order kept
    assert t.points.shape == (16, 3)
    radii = np.linalg.norm(t.points, axis=1)
    assert np.all(radii < 0.1 + 1e-6) and np.all(radii > 0.09)  # on the (faceted) sphere of radius 0.1
    again = ObjectTemplate.load(path, num_points=16, name="ball", scale=0.5)
    np.testing.assert_array_equal(again.points, t.points)


def test_axial_symmetry_axis_is_estimated():
    cyl = trimesh.creation.cylinder(radius=0.1, height=0.5, sections=64)
    R = trimesh.transformations.rotation_matrix(0.7, [1, 0, 0])[:3, :3]
    samples = trimesh.sample.sample_surface(cyl, 4000, seed=0)[0] @ R.T
    axis = symmetry_axis_of(samples)
    assert abs(axis @ (R @ [0, 0, 1])) > 0.99
    flat = trimesh.creation.cylinder(radius=0.3, height=0.05, sections=64)  # a disc: axis is the short one
    assert abs(symmetry_axis_of(trimesh.sample.sample_surface(flat, 4000, seed=0)[0])[2]) > 0.99


def test_a_new_category_without_touching_the_package(tmp_path):
    root = tmp_path / "data"
    (root / "things").mkdir(parents=True)
    trimesh.creation.box(extents=(0.1, 0.2, 0.3)).export(root / "things" / "mug.ply")
    define_category("test_mug", "things/mug.ply", symmetry="axial", module=__name__)
    cat = registry.build("object", {"name": "test_mug"})
    t = cat.template(root, num_points=8)
    assert t.points.shape == (8, 3) and t.symmetry == "axial" and t.symmetry_axis is not None
    missing = registry.build("object", {"name": "test_mug", "template": "things/cup.ply"})
    with pytest.raises(FileNotFoundError, match=r"mug\.ply"):  # the error lists what is there
        missing.template(root)


def test_bad_meshes_are_rejected():
    with pytest.raises(ValueError, match="triangle"):
        ObjectTemplate.from_mesh(np.zeros((4, 3)), np.zeros((0, 3), int), name="x")
    with pytest.raises(ValueError, match="zero surface"):
        ObjectTemplate.from_mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), name="x")
