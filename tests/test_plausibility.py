"""Physical plausibility metrics on constructed cases with a known answer (tho.metrics.plausibility)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from tho.metrics.plausibility import plausibility_sums, signed_distances

HALF = 0.1  # a 20 cm box centred at the origin


def box(open_face: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    m = trimesh.creation.box(extents=(2 * HALF,) * 3)
    faces = m.faces
    if open_face:  # drop the two triangles of the -x side: a template with a hole
        keep = ~np.all(m.vertices[faces][:, :, 0] < -HALF + 1e-9, axis=1)
        faces = faces[keep]
        assert not trimesh.Trimesh(m.vertices, faces).is_watertight
    return torch.tensor(m.vertices), torch.tensor(faces)


def body(*points) -> torch.Tensor:
    """A 'body' of a few far-away vertices plus the given ones (the metrics read vertices only)."""
    far = [[1.0, 1.0, 1.0], [1.2, 0.9, 1.0], [-1.0, 1.1, 0.8]]
    return torch.tensor(far + [list(p) for p in points], dtype=torch.float64)


def sums(pred_h, gt_h, pred_o, gt_o, faces, **kw):
    s, c = plausibility_sums(pred_h, gt_h, pred_o, gt_o, faces, **kw)
    return {k: s[k] / c[k] if c[k] > 0 else None for k in s}, c


@pytest.mark.parametrize("open_face", [False, True])
def test_a_body_3cm_inside_a_box(open_face):
    v, f = box(open_face)
    inside = body([HALF - 0.03, 0.0, 0.0])  # 3 cm through the +x face
    touching = body([HALF + 0.005, 0.0, 0.0])  # 5 mm outside: contact, no penetration
    pred_h = torch.stack([inside, touching])
    obj = v.expand(2, -1, -1)
    sd = signed_distances(pred_h, obj, f)
    assert sd[0, -1] == pytest.approx(-0.03, abs=1e-9) and sd[1, -1] == pytest.approx(0.005, abs=1e-9)
    m, c = sums(pred_h, pred_h, obj, obj, f)
    assert m["pen_depth"] == pytest.approx(1.5, abs=1e-7)  # 3 cm in one frame of two
    assert m["pen_ratio"] == pytest.approx(50.0)  # deeper than 1 cm in one frame of two
    assert c["pen_depth"] == 2


def test_an_object_10cm_from_the_hand_floats_and_misses_the_contact():
    v, f = box()
    hand_gt = body([HALF + 0.01, 0.0, 0.0], [HALF + 0.015, 0.01, 0.0])  # ground truth: hand on the box
    hand_pred = body([HALF + 0.10, 0.0, 0.0], [HALF + 0.105, 0.01, 0.0])  # prediction: 10 cm away
    m, c = sums(hand_pred[None], hand_gt[None], v[None], v[None], f)
    assert m["float_ratio"] == 100.0 and c["float_ratio"] == 1
    assert m["contact_r"] == 0.0
    assert m["contact_p"] is None  # no predicted contact: precision undefined, the frame not counted
    # the same hand 4 cm away is not floating (threshold 5 cm)
    near = body([HALF + 0.04, 0.0, 0.0], [HALF + 0.045, 0.01, 0.0])
    assert sums(near[None], hand_gt[None], v[None], v[None], f)[0]["float_ratio"] == 0.0


def test_contact_precision_and_recall_per_vertex():
    v, f = box()
    d_gt = [0.005, 0.01, 0.015, 0.019, 0.10]  # vertices 3..6 in contact (< 2 cm), 7 not
    d_pr = [0.30, 0.30, 0.015, 0.005, 0.01]  # vertices 5, 6, 7 in contact
    gt = body(*[[HALF + d, 0.02 * i, 0.0] for i, d in enumerate(d_gt)])
    pr = body(*[[HALF + d, 0.02 * i, 0.0] for i, d in enumerate(d_pr)])
    m, _ = sums(pr[None], gt[None], v[None], v[None], f)
    assert m["contact_p"] == pytest.approx(100 * 2 / 3)  # {5, 6} of {5, 6, 7}
    assert m["contact_r"] == pytest.approx(100 * 2 / 4)  # {5, 6} of {3, 4, 5, 6}


def test_foot_skating_on_planted_feet():
    v, f = box()
    T = 5
    gt_feet = torch.zeros(T, 2, 3, dtype=torch.float64)  # both feet planted
    pred_feet = gt_feet.clone()
    pred_feet[:, 0, 0] = 0.03 * torch.arange(T)  # the left foot slides 3 cm per frame
    h = body([0.5, 0.5, 0.5]).expand(T, -1, -1)
    m, c = sums(h, h, v.expand(T, -1, -1), v.expand(T, -1, -1), f, pred_feet=pred_feet, gt_feet=gt_feet)
    assert m["skate_ratio"] == 100.0 and c["skate_ratio"] == T - 1
    assert m["skate_slide"] == pytest.approx(1.5)  # (3 + 0) / 2 cm per planted foot and frame pair
    # a ground-truth step (the foot moves 5 cm) is not planted: the prediction following it does not skate
    gt_feet[:, 0, 0] = 0.05 * torch.arange(T)
    pred_feet[:, 0, 0] = 0.05 * torch.arange(T)
    m, _ = sums(h, h, v.expand(T, -1, -1), v.expand(T, -1, -1), f, pred_feet=pred_feet, gt_feet=gt_feet)
    assert m["skate_ratio"] == 0.0 and m["skate_slide"] == 0.0
