"""Camera model: agreement with OpenCV, skew, undistortion, published sample rows."""

import cv2
import numpy as np
import pytest

from pop3d.camera import Camera, scale_pixels

# Seq 11 Cam1 calibration and sample rows, as printed in the 3D-POP notebook.
K11 = np.array([[2.59508672e03, 0, 1.88880841e03], [0, 2.58421916e03, 1.07006769e03], [0, 0, 1]])
D11 = np.array([0.03526348, -0.06382786, -0.0028523, -0.00257857, 0.05049459])
R11 = [2.0785023, 0.63161726, -0.38156706]
T11 = [-111.32829078, -391.99840745, 3473.73214315]


def _cam(dist=D11, K=K11):
    return Camera(K, dist, R11, T11, (3840, 2160), "Cam1")


def test_reproduces_published_sample_rows():
    cam = _cam()
    bp1 = [11.344204, 1818.814082, 203.653941]
    bp2 = [26.958446, 1801.437589, 205.398796]
    uv = cam.project(np.array([bp1, bp2]))
    assert uv[0] == pytest.approx([2414.089111, 277.866302], abs=1e-3)
    assert uv[1, 0] == pytest.approx(2418.077393, abs=1e-3)


def test_matches_cv2_project_points_without_skew():
    rng = np.random.default_rng(0)
    X = rng.uniform([-1500, -1800, 0], [1500, 1800, 300], size=(5000, 3))
    cam = _cam()
    ref = cv2.projectPoints(X, cam.rvec, cam.tvec, cam.K, cam.dist)[0].reshape(-1, 2)
    assert np.max(np.abs(cam.project(X) - ref)) < 1e-6


def test_skew_is_applied_unlike_cv2():
    K = K11.copy()
    K[0, 1] = 5.0
    cam = _cam(K=K)
    X = np.array([[0.0, 0.0, 100.0], [500.0, 800.0, 50.0]])
    xy = cam.to_camera(X)[:, :2] / cam.to_camera(X)[:, 2:]
    from pop3d.lens import distort

    xd = np.stack(distort(cam.lens, xy[:, 0], xy[:, 1]), axis=-1)
    expected_u = K[0, 0] * xd[:, 0] + 5.0 * xd[:, 1] + K[0, 2]
    assert cam.project(X)[:, 0] == pytest.approx(expected_u, abs=1e-9)
    # round trip through the inverse
    assert cam.undistort_points(cam.project(X)) == pytest.approx(xy, abs=1e-10)


def test_undistort_converges_for_strong_distortion():
    strong = np.array([-0.45, 0.25, 0.001, -0.001, -0.08])
    cam = _cam(dist=strong)
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.6, 0.6, size=(2000, 2))
    from pop3d.lens import distort

    xd = np.stack(distort(cam.lens, xy[:, 0], xy[:, 1]), axis=-1)
    px = np.stack([cam.K[0, 0] * xd[:, 0] + cam.K[0, 2], cam.K[1, 1] * xd[:, 1] + cam.K[1, 2]], -1)
    back = cam.undistort_points(px)
    assert np.max(np.abs(back - xy)) < 1e-10
    # OpenCV's default 5 iterations are visibly worse on the same points
    cvback = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, strong).reshape(-1, 2)
    assert np.max(np.abs(cvback - xy)) > 1e-6


def test_nan_propagates_and_shapes_are_kept():
    cam = _cam()
    X = np.full((2, 3, 3), np.nan)
    X[0, 0] = [0, 0, 100]
    uv = cam.project(X)
    assert uv.shape == (2, 3, 2)
    assert np.isfinite(uv[0, 0]).all() and np.isnan(uv[1]).all()


def test_scaled_camera_and_scale_pixels_agree():
    cam = _cam()
    small = cam.scaled(0.25)
    X = np.array([[100.0, 200.0, 150.0], [-700, 1200, 80]])
    assert small.size == (960, 540)
    assert small.project(X) == pytest.approx(scale_pixels(cam.project(X), 0.25), abs=1e-9)
    # pixel centre convention: the centre of the top-left 4x4 block maps to pixel 0
    assert scale_pixels([[1.5, 1.5]], 0.25)[0] == pytest.approx([0.0, 0.0])


def test_center_and_in_front():
    cam = _cam()
    assert cam.center[2] > 1000  # above the floor
    assert cam.in_front(np.array([[0.0, 0.0, 0.0]]))[0]
    assert not cam.in_front(cam.center[None] - 10 * cam.optical_axis)[0]
