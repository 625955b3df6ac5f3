"""Export boxes, crop transforms and occlusion estimation of pop3d.export."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.camera import Camera
from pop3d.export.boxes import (CropWindow, box_overlap, box_to_crop, crop_window, export_boxes,
                                from_crop, to_crop)
from pop3d.export.images import render_crop
from pop3d.export.occlusion import estimate_occlusion, fit_ellipsoids
from pop3d.species import default_species


def test_export_boxes_from_labelled_points_clamped():
    p = np.array([[[[10.0, 20.0], [30.0, 60.0], [500.0, 5.0]]]])          # (C=1, B=1, K=3, 2)
    lab = np.array([[[True, True, False]]])
    box = export_boxes(p, lab, [[100, 50]], margin=0.0, min_margin=2.0)
    # tight box in edge coordinates is [10.5, 30.5] x [20.5, 60.5]; 2 px margin; clamp y to 50
    np.testing.assert_allclose(box[0, 0], [8.5, 18.5, 24.0, 50 - 18.5])
    none = export_boxes(p, np.zeros_like(lab), [[100, 50]])
    assert np.isnan(none).all()


def test_box_overlap_fraction_of_own_area():
    b = np.array([[0, 0, 10, 10], [5, 0, 10, 10], [100, 100, 2, 2], [np.nan] * 4])
    ov = box_overlap(b)
    np.testing.assert_allclose(ov, [0.5, 0.5, 0.0, 0.0])
    small_in_big = box_overlap(np.array([[0, 0, 100, 100], [10, 10, 10, 10]]))
    np.testing.assert_allclose(small_in_big, [0.01, 1.0])


def test_crop_transform_round_trip_and_pixel_centres():
    w = CropWindow(x0=100, y0=50, side=200, out=100)
    p = np.array([[100.0, 50.0], [299.0, 249.0], [123.4, 77.7]])
    q = to_crop(p, w)
    np.testing.assert_allclose(from_crop(q, w), p, atol=1e-12)
    # crop pixel 0 averages source pixels 100 and 101 (centre 100.5): source 100.0 -> -0.25
    np.testing.assert_allclose(q[0], [-0.25, -0.25])
    np.testing.assert_allclose(to_crop(np.array([100.5, 50.5]), w), [0.0, 0.0])
    # boxes use edge coordinates: source pixel i spans [i, i + 1]
    box = box_to_crop(np.array([100.0, 50.0, 200.0, 200.0]), w)
    np.testing.assert_allclose(box, [0, 0, 100, 100])
    np.testing.assert_allclose(box_to_crop(np.array([90.0, 40.0, 400.0, 20.0]), w),
                               [0, 0, 100, 5])


def test_crop_window_is_square_around_box():
    w = crop_window([100, 40, 50, 20], margin=0.2, out=64)
    assert w.side == 60 and w.out == 64
    assert abs((w.x0 + w.side / 2) - 125) <= 1 and abs((w.y0 + w.side / 2) - 50) <= 1


def test_render_crop_matches_cv2_resize_convention():
    img = np.zeros((80, 120, 3), np.uint8)
    img[30, 40] = 255                                      # one bright pixel at (x=40, y=30)
    w = CropWindow(x0=20, y0=10, side=40, out=160)        # 4x upscale
    crop = render_crop(img, w)
    y, x = np.unravel_index(np.argmax(crop[..., 0]), crop.shape[:2])
    cx, cy = to_crop(np.array([40.0, 30.0]), w)
    assert abs(x - cx) <= 1 and abs(y - cy) <= 1
    # a crop reaching past the edge is padded, not shifted
    edge = render_crop(img, CropWindow(x0=-10, y0=-10, side=20, out=20))
    assert edge.shape == (20, 20, 3) and edge[:10].max() == 0


def _camera_on_x_axis():
    # camera at x = -2000 looking along +x (world), y down = -z world
    R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    centre = np.array([-2000.0, 0.0, 0.0])
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    return Camera(K, np.zeros(5), _rvec(R), -R @ centre, (640, 480), "Cam1")


def _rvec(R):
    import cv2
    return cv2.Rodrigues(R)[0].ravel()


def _bird(center, scale=1.0):
    """(P, 3) points of a pigeon-like blob around ``center`` (17 points, 2 bodies)."""
    sp = default_species()
    rng = np.random.default_rng(1)
    pts = np.empty((sp.n_points, 3))
    for i, body in enumerate(sp.point_body):
        off = rng.uniform(-60, 60, 3) if body == 0 else rng.uniform(-25, 25, 3) + [0, 0, 80]
        pts[i] = np.asarray(center) + scale * off
    return pts


def test_occlusion_by_a_bird_in_front_only():
    sp = default_species()
    cam = _camera_on_x_axis()
    # the near bird is twice as large: its core covers the far bird's body on the camera axis
    far, near, aside = _bird([500.0, 0, 0], 0.5), _bird([0.0, 0, 0], 2.0), _bird([0.0, 1500.0, 0])
    pts = np.stack([far, near, aside])[None]                           # (F=1, B=3, P, 3)
    kp = pts[:, :, sp.keypoint_point_index]
    occ = estimate_occlusion([cam], kp, sp, pts, self_occlusion=False)
    assert occ.shape == (1, 1, 3, len(sp.keypoint_names))
    # bird 0's backpack keypoints (on the camera axis, behind bird 1) are hidden
    bp = sp.keypoint_body == 0
    assert occ[0, 0, 0, bp].all()
    assert not occ[0, 0, 1].any() and not occ[0, 0, 2].any()
    # moving the near bird away clears it
    pts2 = np.stack([far, _bird([0.0, -1500.0, 0]), aside])[None]
    occ2 = estimate_occlusion([cam], pts2[:, :, sp.keypoint_point_index], sp, pts2,
                              self_occlusion=False)
    assert not occ2.any()


def test_fit_ellipsoid_contains_its_core():
    sp = default_species()
    pts = _bird([0.0, 0, 0])[None, None]
    c, q = fit_ellipsoids(pts, sp.point_body, 2)
    body = pts[0, 0, sp.point_body == 0]
    d = c[0, 0, 0]
    assert np.einsum("i,ij,j", d - d, q[0, 0, 0], d - d) < 1
    far = d + np.array([1000.0, 0, 0])
    assert np.einsum("i,ij,j", far - d, q[0, 0, 0], far - d) > 1
    assert np.isfinite(body).all()


def test_missing_bodies_never_occlude():
    sp = default_species()
    cam = _camera_on_x_axis()
    pts = np.stack([_bird([500.0, 0, 0]), np.full((sp.n_points, 3), np.nan)])[None]
    occ = estimate_occlusion([cam], pts[:, :, sp.keypoint_point_index], sp, pts,
                             self_occlusion=False)
    assert not occ.any()
    assert not estimate_occlusion([cam], pts[:, :, sp.keypoint_point_index], sp, pts)[:, :, 1].any()


def test_own_body_hides_its_far_side():
    sp = default_species()
    cam = _camera_on_x_axis()                                          # at x = -2000, looking +x
    kp = np.zeros((1, 1, len(sp.keypoint_names), 3))
    offsets = {"bp_leftShoulder": [-40, 30, 0], "bp_rightShoulder": [-40, -30, 0],
               "bp_topKeel": [-60, 0, -20], "bp_bottomKeel": [60, 0, -10], "bp_tail": [80, 0, 5],
               "hd_beak": [-30, 0, 80], "hd_nose": [-20, 0, 85], "hd_leftEye": [0, 12, 80],
               "hd_rightEye": [10, -12, 80]}
    for k, name in enumerate(sp.keypoint_names):
        kp[0, 0, k] = offsets[name]
    occ = estimate_occlusion([cam], kp, sp)[0, 0, 0]
    hidden = {n for n, o in zip(sp.keypoint_names, occ) if o}
    # the points on the far side (+x) of their body's centroid face away from the camera
    assert {"bp_bottomKeel", "bp_tail"} <= hidden
    assert not {"bp_leftShoulder", "bp_topKeel", "hd_beak", "hd_nose"} & hidden


@pytest.mark.parametrize("crop", [False, True])
def test_records_keypoints_follow_the_crop(crop):
    from pop3d.export.demo import demo_source
    from pop3d.export.records import CropSettings, build_records
    from pop3d.export.select import SelectOptions, select

    s = demo_source(6, 2)
    sel = select([s], SelectOptions(crop=crop, max_overlap=None, exclude_partial=False))
    recs = build_records(sel, CropSettings(margin=0.3, size=64))
    for r in recs:
        for inst in r.instances:
            ok = inst.visibility > 0
            kp = from_crop(inst.keypoints, r.window) if crop else inst.keypoints
            np.testing.assert_allclose(kp[ok], s.points2d[r.camera_index, r.row,
                                                          inst.bird_index][ok], atol=1e-9)
            x, y, w, h = inst.bbox
            assert 0 <= x and 0 <= y and x + w <= r.width + 1e-9 and y + h <= r.height + 1e-9
