"""The numpy z-buffer rasteriser: coverage, depth, barycentrics, occlusion, shading."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tho.vis.raster import (
    composite,
    concat_meshes,
    interpolate,
    lambert,
    rasterize,
    render_masks,
    shade,
    solid_checker,
    vertex_normals,
)

K = np.array([[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]])
W, H = 64, 48


def _lift(pixels: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Camera-frame points that project to ``pixels [N, 2]`` at depths ``z [N]``."""
    x = (pixels[:, 0] - K[0, 2]) / K[0, 0] * z
    y = (pixels[:, 1] - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=1)


def test_triangle_coverage_is_exact_with_integer_pixel_centres() -> None:
    # edges kept off the pixel centres, so that rounding cannot decide the coverage
    corners = np.array([[10.2, 10.2], [30.1, 10.2], [10.2, 30.1]])
    verts = _lift(corners, np.array([2.0, 2.0, 2.0]))
    frags = rasterize(verts, np.array([[0, 1, 2]]), K, W, H)
    ys, xs = np.mgrid[0:H, 0:W]
    cx, cy = xs, ys
    expected = (cx >= 10.2) & (cy >= 10.2) & (cx + cy <= 40.3)
    assert np.array_equal(frags.face_index >= 0, expected)
    assert np.allclose(frags.depth[expected], 2.0)
    assert np.all(np.isinf(frags.depth[~expected]))
    assert np.allclose(frags.bary[expected].sum(axis=1), 1.0, atol=1e-5)


def test_barycentrics_are_perspective_correct() -> None:
    # a slanted triangle: interpolated camera-frame points must lie on each pixel's ray
    verts = _lift(np.array([[5.0, 5.0], [60.0, 8.0], [20.0, 45.0]]), np.array([1.0, 4.0, 2.0]))
    frags = rasterize(verts, np.array([[0, 1, 2]]), K, W, H)
    fg = frags.face_index >= 0
    pts = interpolate(frags, np.array([[0, 1, 2]]), verts)[fg]
    ys, xs = np.nonzero(fg)
    u = pts[:, 0] / pts[:, 2] * K[0, 0] + K[0, 2]
    v = pts[:, 1] / pts[:, 2] * K[1, 1] + K[1, 2]
    assert np.allclose(u, xs, atol=1e-3) and np.allclose(v, ys, atol=1e-3)
    assert np.allclose(pts[:, 2], frags.depth[fg], atol=1e-4)


def test_cube_front_face_and_depth() -> None:
    cube = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    verts = np.asarray(cube.vertices) + [0.0, 0.0, 5.0]
    frags = rasterize(verts, cube.faces, K, W, H)
    # the front face z = 4.8 spans +-0.2 * 100 / 4.8 pixels around the principal point
    half = 0.2 * 100.0 / 4.8
    ys, xs = np.mgrid[0:H, 0:W]
    inside = (np.abs(xs - 32) <= half) & (np.abs(ys - 24) <= half)
    strict = (np.abs(xs - 32) < half - 1e-6) & (np.abs(ys - 24) < half - 1e-6)
    covered = frags.face_index >= 0
    assert np.array_equal(covered & strict, strict) and not (covered & ~inside).any()
    assert np.allclose(frags.depth[strict], 4.8, atol=1e-5)


def test_nearer_mesh_wins_whatever_the_order() -> None:
    quad = np.array([[0, 1, 2], [0, 2, 3]])
    square = np.array([[8.2, 8.2], [40.2, 8.2], [40.2, 40.2], [8.2, 40.2]])
    near = _lift(square, np.full(4, 2.0))
    far = _lift(square + 10.0, np.full(4, 3.0))
    for order in ((near, far), (far, near)):
        verts, faces, ids = concat_meshes([(order[0], quad), (order[1], quad)])
        masks = render_masks(rasterize(verts, faces, K, W, H), ids, 2)
        near_mask = masks[0] if order[0] is near else masks[1]
        far_mask = masks[1] if order[0] is near else masks[0]
        ys, xs = np.mgrid[0:H, 0:W]
        in_near = (xs >= 8.2) & (xs <= 40.2) & (ys >= 8.2) & (ys <= 40.2)
        in_far = (xs >= 18.2) & (xs <= 50.2) & (ys >= 18.2) & (ys <= 50.2)
        assert np.array_equal(near_mask, in_near)
        assert np.array_equal(far_mask, in_far & ~in_near)


def test_faces_behind_the_camera_and_off_screen_are_skipped() -> None:
    tri = np.array([[0, 1, 2]])
    behind = _lift(np.array([[10.0, 10.0], [30.0, 10.0], [10.0, 30.0]]), np.full(3, 1.0)) * [1, 1, -1]
    assert (rasterize(behind, tri, K, W, H).face_index < 0).all()
    off = _lift(np.array([[-50.0, 10.0], [20.0, 10.0], [-50.0, 30.0]]), np.full(3, 1.0))
    frags = rasterize(off, tri, K, W, H)
    assert (frags.face_index >= 0).any() and not (frags.face_index[:, 25:] >= 0).any()
    with pytest.raises(ValueError, match="face indices"):
        rasterize(off, np.array([[0, 1, 5]]), K, W, H)


def test_lambert_shading_and_checker_texture() -> None:
    n = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    p = np.array([[0.0, 0.0, 2.0]] * 3)
    rgb = lambert(n, p, np.ones((3, 3), np.float32), light_dir=(0.0, 0.0, -1.0), ambient=0.2)
    # facing the light (and the camera) is fully lit; back-facing is turned round; grazing = ambient
    assert np.allclose(rgb[0], 1.0) and np.allclose(rgb[1], 1.0) and np.allclose(rgb[2], 0.2)
    tex = solid_checker(np.array([[0.05, 0.0, 0.0], [0.15, 0.0, 0.0]]), 0.1, (1, 0, 0), (0, 0, 1))
    assert np.allclose(tex, [[1, 0, 0], [0, 0, 1]])
    over = composite(np.zeros((2, 2, 3)), np.ones((2, 2, 3)), np.array([[True, False], [False, False]]))
    assert over[0, 0].tolist() == [1, 1, 1] and over[1, 1].tolist() == [0, 0, 0]


def test_shade_and_vertex_normals_of_a_sphere() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    vn = vertex_normals(sphere.vertices, sphere.faces)
    assert np.allclose(vn, sphere.vertices / 0.5, atol=2e-2)
    batch = vertex_normals(np.stack([sphere.vertices, 2 * sphere.vertices]), sphere.faces)
    assert np.allclose(batch[1], vn, atol=1e-6)
    verts = np.asarray(sphere.vertices) + [0.0, 0.0, 3.0]
    frags = rasterize(verts, sphere.faces, K, W, H)
    rgb = shade(frags, verts, sphere.faces, np.full((len(verts), 3), 0.8), light_dir=(0.0, 0.0, -1.0), ambient=0.0)
    fg = frags.face_index >= 0
    assert (rgb[~fg] == 0).all()
    centre = rgb[24, 32, 0]
    rim = rgb[fg][:, 0].min()
    assert centre > 0.75 and rim < 0.5 * centre  # brightest where the surface faces the light
