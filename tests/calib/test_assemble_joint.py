"""All cameras' poses, time offsets and clock drifts refined together on mo-cap markers."""

import cv2
import numpy as np

from pop3d.calib import extrinsics
from pop3d.calib.synccheck import interpolate_points
from pop3d.camera import Camera

K = np.array([[873.0, 0, 640.0], [0, 873.0, 360.0], [0, 0, 1]])
SIZE = (1280, 720)


def _cameras():
    out = []
    for ang in (20, 140):
        a = np.radians(ang)
        centre = np.array([3000 * np.cos(a), 3000 * np.sin(a), 1500.0])
        z = -centre / np.linalg.norm(centre)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        out.append(Camera(K, np.zeros(5), cv2.Rodrigues(R)[0].ravel(), -R @ centre, SIZE, f"Cam{len(out) + 1}"))
    return out


def _walk(rate=100.0, seconds=40.0, markers=8, seed=5):
    rng = np.random.default_rng(seed)
    t = np.arange(int(rate * seconds)) / rate
    phase = rng.uniform(0, 2 * np.pi, markers)
    return np.stack([500 * np.cos(0.9 * t[:, None] + phase), 500 * np.sin(0.7 * t[:, None] + phase),
                     150 + 60 * np.sin(3.1 * t[:, None] + phase)], -1)  # (T, M, 3) ~0.5 m/s


def test_drift_and_offset_of_each_camera_come_back_with_the_pose():
    """40 s of markers seen by 2 cameras whose clocks are off by (+3, -2) ms and drift (+60, -35) ppm,
    0.4 px noise, 5 % gross mismatches: drift within 10 ppm, offset within 0.3 ms, centre within 3 mm;
    the stated 1-sigma of the drift and of the centre cover their errors."""
    rng = np.random.default_rng(11)
    rate = 100.0
    pts = _walk(rate)
    T, M = pts.shape[:2]
    true = _cameras()
    lags, drifts = [3.0, -2.0], [60.0, -35.0]
    obs, start = [], []
    for cam, lag, drift in zip(true, lags, drifts):
        n = 3000
        mf = rng.uniform(5, T - 6, n)
        col = rng.integers(0, M, n)
        shift = lag * rate / 1e3 + drift * 1e-6 * (mf - mf.mean())
        X = interpolate_points(pts[:, col], 0, mf + shift)[np.arange(n), np.arange(n)]
        px = cam.project(X) + rng.normal(0, 0.4, (n, 2))
        bad = rng.random(n) < 0.05
        px[bad] += rng.uniform(-30, 30, (bad.sum(), 2))
        obs.append(extrinsics.CameraObservations(mf, col, px))
        start.append(cam.with_pose(cam.rvec + rng.normal(0, 0.003, 3), cam.tvec + rng.normal(0, 20, 3)))
    cams, got_lags, _, (got_drifts, sd, centre_sd) = extrinsics.refine_poses_and_offsets(
        start, obs, pts, 0, rate, [(-20, 20)] * 2, drift_bounds_ppm=[(-200, 200)] * 2)
    for c, tc, lag, lag_t, d, d_t, s, cs in zip(cams, true, got_lags, lags, got_drifts, drifts, sd, centre_sd):
        err = np.linalg.norm(c.center - tc.center)
        assert err < 3.0
        assert 0 < cs < 3.0 and err < 4 * cs + 0.2  # the predicted centre sd is of the size of the error
        assert abs(lag - lag_t) < 0.3
        assert abs(d - d_t) < 10.0
        assert 0 < s < 15.0 and abs(d - d_t) < 4 * s + 1.0  # the stated uncertainty covers the error

