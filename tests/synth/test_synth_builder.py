"""pop3d.synth.builder: real Camera and Sequence objects for tests, checked against independent maths."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import pop3d
from pop3d.bbox import published_bbox
from pop3d.sequence import Sequence
from pop3d.synth.builder import (corner_cameras, ring_cameras, sequence_from_points, small_sequence,
                                 walking_sequence)
from pop3d.synth.rig import look_at


def test_look_at_puts_the_target_on_the_optical_axis():
    centre, target = np.array([1800.0, -2100.0, 1600.0]), np.array([0.0, 0.0, 150.0])
    rvec, tvec = look_at(centre, target)
    R = cv2.Rodrigues(rvec)[0]
    cam_target = R @ target + tvec
    assert np.allclose(cam_target[:2], 0, atol=1e-9) and cam_target[2] > 0
    assert np.allclose(-R.T @ tvec, centre)
    assert (R @ np.array([0.0, 0.0, 1.0]))[1] < 0  # world up is image up (camera y points down)


@pytest.mark.parametrize("cams", [ring_cameras(), corner_cameras()])
def test_every_camera_sees_the_arena_centre_at_its_principal_point(cams):
    centre = np.array([0.0, 0.0, 0.0]) if cams[0].size == (3840, 2160) else np.array([0.0, 0.0, 150.0])
    for cam in cams:
        px, _ = cv2.projectPoints(centre.reshape(1, 1, 3), cam.rvec, cam.tvec, cam.K, cam.dist)
        assert np.allclose(px.ravel(), cam.K[:2, 2], atol=1e-6)
    assert [c.name for c in cams] == ["Cam1", "Cam2", "Cam3", "Cam4"]


def test_small_sequence_is_a_real_sequence_with_published_boxes():
    seq = small_sequence(n_frames=5)
    assert isinstance(seq, Sequence)
    C, F, B, P = 4, 5, 2, seq.species.n_points
    assert seq.points3d.shape == (F, B, P, 3) and seq.points2d.shape == (C, F, B, P, 2)
    assert seq.bbox.shape == (C, F, B, 4) and seq.n_frames == F
    assert np.isnan(seq.points3d[3, 0, seq.species.body_point_index("hd")]).all()
    raw = seq.cameras[1].project(seq.points3d)
    assert np.allclose(seq.bbox[1], published_bbox(raw, seq.species.point_is_marker), equal_nan=True)
    assert [s.video_to_mocap(np.array([150.0]))[0] for s in seq.sync] == [601.0] * C


def test_small_sequence_survives_the_published_writer_and_reader(tmp_path):
    seq = small_sequence(n_frames=4)
    back = pop3d.read_sequence(pop3d.write_sequence(seq, tmp_path))
    assert back.name == seq.name and back.birds == seq.birds
    assert np.allclose(back.points3d, seq.points3d, equal_nan=True, atol=1e-4)
    assert np.allclose(back.points2d, seq.points2d, equal_nan=True, atol=1e-4)


def test_walking_sequence_boxes_pad_the_points_and_keep_points_outside():
    seq = walking_sequence(n_frames=20, n_birds=2)
    assert seq.points2d.shape[:4] == (4, 20, 2, seq.species.n_points)
    lo = np.nanmin(seq.points2d, axis=3)
    assert np.allclose(seq.bbox[..., :2], lo - 20)
    head = seq.species.point_body == 1
    assert np.isnan(seq.points3d[10:15, 1][:, head]).all() and not np.isnan(seq.points3d[10:15, 0]).any()
    assert seq.frame_counts == [20] * 4 and seq.video_paths == [None] * 4


def test_points_outside_an_image_are_hidden_by_default():
    cams = corner_cameras()
    pts = walking_sequence(n_frames=3, n_birds=2).points3d.copy()
    pts[:, 1] += [6000.0, 0.0, 0.0]  # bird 1 walks out of most views
    seq = sequence_from_points(pts, cams, ["a", "b"])
    for c, cam in enumerate(cams):
        raw = cam.project(pts)
        inside = cam.in_image(raw)
        assert np.array_equal(np.isnan(seq.points2d[c]).any(-1), ~inside | np.isnan(raw).any(-1))
    assert np.isnan(seq.points2d[:, :, 1]).any() and not np.isnan(seq.points2d[:, :, 0]).all()
    kept = sequence_from_points(pts, cams, ["a", "b"], hide_outside=False)
    assert np.allclose(kept.points2d, np.stack([c.project(pts) for c in cams]))
