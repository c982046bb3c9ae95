"""Pictures of results (tho.vis): rendering, the side camera, the contact heatmap, plots, video."""

from __future__ import annotations

import cv2
import imageio.v2 as imageio
import numpy as np
import pytest
import trimesh

from tho.geometry import project
from tho.vis.cameras import look_at, side_camera
from tho.vis.contact import contact_figure, heat_colors, spread_matrix, token_contact, vertex_heat
from tho.vis.render import BACKGROUND, HUMAN_COLOR, OBJECT_COLOR, Mesh, render_meshes
from tho.vis.trajectory import trajectory_figure
from tho.vis.video import VideoWriter, even_size

K = np.array([[60.0, 0.0, 32.0], [0.0, 60.0, 24.0], [0.0, 0.0, 1.0]])


def square(z: float, half: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    verts = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return verts, np.array([[0, 1, 2], [0, 2, 3]])


def test_meshes_cover_their_pixels_and_the_nearer_one_wins():
    near, far = square(2.0, 0.2), square(3.0, 0.6)
    image = render_meshes([Mesh(*far, OBJECT_COLOR), Mesh(*near, HUMAN_COLOR)], K, 64, 48)
    centre, ring, corner = image[24, 32].astype(float), image[24, 18].astype(float), image[2, 2]
    assert centre[2] > centre[0]  # the near (blue) square in front of the far (orange) one
    assert ring[0] > ring[2]  # only the far square there
    np.testing.assert_allclose(corner, np.round(np.array(BACKGROUND) * 255), atol=1)

    frame = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    np.testing.assert_array_equal(render_meshes([Mesh(*near)], K, 64, 48, background=frame, alpha=0.0), frame)
    over = render_meshes([Mesh(*near)], K, 64, 48, background=frame, alpha=0.8)
    assert np.array_equal(over[0], frame[0]) and not np.array_equal(over[24, 32], frame[24, 32])
    with pytest.raises(ValueError, match="colours"):
        render_meshes([Mesh(*near, np.ones((3, 3)))], K, 64, 48)


def test_the_side_camera_frames_the_scene_from_the_side():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(500, 3)) * [0.3, 0.6, 0.3] + [0.4, 0.1, 3.0]
    cam = side_camera(points, 160, 120, angle_deg=90.0, fill=0.8)
    pix = project(cam.K, cam.to_camera(points))
    centre = project(cam.K, cam.to_camera(points.mean(0)[None]))[0]
    np.testing.assert_allclose(centre, [80, 60], atol=1e-6)
    assert pix.min() >= 0 and (pix[:, 0].max() <= 160) and (pix[:, 1].max() <= 120)
    assert max(np.ptp(pix[:, 0]) / 160, np.ptp(pix[:, 1]) / 120) > 0.5  # the scene fills the frame
    # the camera went round the vertical axis: same height and distance, optical axes at 90 degrees
    mean = points.mean(0)
    assert cam.eye[1] == pytest.approx(0.0, abs=1e-9)
    assert np.linalg.norm(cam.eye - mean) == pytest.approx(np.linalg.norm(mean))
    assert abs(cam.R[2] @ (mean / np.linalg.norm(mean))) < 0.2
    np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-9)
    # looking down +z with the image y axis along +y is the identity rotation
    np.testing.assert_allclose(look_at(np.zeros(3), np.array([0.0, 0.0, 2.0]), np.array([0.0, 1.0, 0.0])), np.eye(3))


def test_the_contact_heat_follows_the_attended_token():
    body = trimesh.creation.capsule(height=1.0, radius=0.2, count=[16, 16])
    verts = np.asarray(body.vertices)
    tokens = np.linspace(0, len(verts) - 1, 24).astype(int)
    spread = spread_matrix(verts, tokens)
    np.testing.assert_allclose(np.asarray(spread.sum(axis=1)).ravel(), 1.0)

    attention = np.full((2, 5, 24), 1 / 24)  # [T, N_o, N_h]: frame 1 attends to token 7
    attention[1, :, 7] += 0.5
    contact = token_contact(attention)
    assert contact.shape == (2, 24)
    heat = vertex_heat(contact, spread)
    assert np.all(heat[0] == 0)  # uniform attention: no contact
    hottest = verts[np.argmax(heat[1])]
    distance = np.linalg.norm(verts - verts[tokens[7]], axis=1)
    assert np.linalg.norm(hottest - verts[tokens[7]]) < np.median(distance) / 4
    assert heat[1][distance > np.median(distance)].max() < 0.05
    colors = heat_colors(heat[1])
    assert colors.shape == (len(verts), 3) and not np.allclose(colors[np.argmax(heat[1])], colors[np.argmin(heat[1])])

    png = contact_figure([np.zeros((30, 20, 3), np.uint8)] * 2, ["a", "b"])
    assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR) is not None


def test_trajectory_plot(tmp_path):
    t = np.arange(10)
    curve = np.stack([t, t**2, -t], axis=1) / 10.0
    png = trajectory_figure(t, {"prediction": curve, "ground truth": None}, {"prediction": curve, "initialisation": curve})
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[1] > image.shape[0] > 200
    with pytest.raises(ValueError, match=r"pelvis/prediction must be \[10, 3\]"):
        trajectory_figure(t, {"prediction": curve[:5]}, {})


def test_video_round_trip(tmp_path):
    assert even_size(161, 121) == (160, 120)
    frames = [np.full((24, 32, 3), 40 * i, np.uint8) for i in range(5)]
    with VideoWriter(tmp_path / "v.mp4", 30) as video:
        for f in frames:
            video.write(f)
        with pytest.raises(ValueError, match="the video 32x24"):
            video.write(np.zeros((20, 32, 3), np.uint8))
    with imageio.get_reader(tmp_path / "v.mp4") as reader:
        back = [f for f in reader]
    assert len(back) == 5 and back[0].shape == (24, 32, 3)
    assert abs(back[3].mean() - 120) < 4
    with pytest.raises(ValueError, match="even width and height"), VideoWriter(tmp_path / "odd.mp4", 30) as video:
        video.write(np.zeros((23, 32, 3), np.uint8))


def test_overlay_clip_draws_gt_and_prediction_where_they_project():
    from tho.vis.clip import overlay_clip

    S, T = 48, 3
    crops = np.zeros((T, 5, S, S), np.uint8)
    crops[:, :3] = 40
    K = np.tile(np.array([[60.0, 0, S / 2 - 0.5], [0, 60.0, S / 2 - 0.5], [0, 0, 1]]), (T, 1, 1))
    box = trimesh.creation.box((0.2, 0.2, 0.2))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    gt_h = np.stack([v + [0.0, 0.0, 2.0]] * T)
    pred_h = np.stack([v + [0.4, 0.0, 2.0]] * T)  # shifted right by 12 px
    far = np.stack([v + [0.0, 0.0, 50.0]] * T)  # the object, tiny and far
    clip = overlay_clip(crops, K, f, f, pred_h, far, gt_h, far)
    assert clip.shape == (T, S, 2 * S, 3) and clip.dtype == np.uint8
    gt_px = project(K[0], gt_h[0].mean(0, keepdims=True))[0].round().astype(int)
    pred_px = project(K[0], pred_h[0].mean(0, keepdims=True))[0].round().astype(int)
    left, right = clip[0, :, :S], clip[0, :, S:]
    assert (left[gt_px[1], gt_px[0]] != 40).any() and (right[pred_px[1], pred_px[0]] != 40).any()
    assert (left[pred_px[1], pred_px[0] + 3] == 40).all()  # the GT box is not drawn there
    only_pred = overlay_clip(crops, K, f, f, pred_h, far)
    np.testing.assert_array_equal(only_pred, clip[:, :, S:])
    with pytest.raises(ValueError, match="crops must be uint8"):
        overlay_clip(crops.astype(np.float32), K, f, f, pred_h, far)
