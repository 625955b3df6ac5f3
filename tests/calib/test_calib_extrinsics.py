"""Camera pose from 30 clicked mo-cap markers; multi-camera refinement; correspondence CSV."""

import cv2
import numpy as np
import pytest

from pop3d.calib import extrinsics
from pop3d.calib.synccheck import interpolate_points
from pop3d.camera import Camera
from pop3d.errors import FormatError, Pop3dError
from pop3d.mocap import MocapData
from pop3d.sync import SyncMap

K = np.array([[2595.1, 0, 1888.8], [0, 2584.2, 1070.1], [0, 0, 1]])
DIST = np.array([0.035, -0.064, -0.0029, -0.0026, 0.050])
SIZE = (3840, 2160)
RVEC = np.array([2.07925862, 0.62658516, -0.37314189])
TVEC = np.array([-112.5282086, -392.20386751, 3475.90338056])


def _clicks(n=30, noise=1.0, seed=0):
    """Marker positions on the arena floor up to 0.8 m, visible in the camera; clicks with noise."""
    rng = np.random.default_rng(seed)
    X = np.empty((0, 3))
    while len(X) < n:
        cand = np.column_stack([rng.uniform(-1600, 1600, 200), rng.uniform(-1900, 1900, 200), rng.uniform(30, 800, 200)])
        px, _ = cv2.projectPoints(cand, RVEC, TVEC, K, DIST)
        px = px.reshape(-1, 2)
        inside = (px[:, 0] > 50) & (px[:, 0] < SIZE[0] - 50) & (px[:, 1] > 50) & (px[:, 1] < SIZE[1] - 50)
        X = np.vstack([X, cand[inside]])
    X = X[:n]
    px, _ = cv2.projectPoints(X, RVEC, TVEC, K, DIST)
    return X, px.reshape(-1, 2) + rng.normal(0, noise, (n, 2))


def _angle_deg(r1, r2):
    R = cv2.Rodrigues(r1)[0] @ cv2.Rodrigues(r2)[0].T
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pose_from_30_clicks(seed):
    X, px = _clicks(seed=seed)
    res = extrinsics.solve_extrinsics(X, px, K, DIST, SIZE, volume=X)
    true_c = -cv2.Rodrigues(RVEC)[0].T @ TVEC
    assert np.linalg.norm(res.center - true_c) < 4.0
    assert _angle_deg(res.rvec, RVEC) < 0.05
    assert 0.5 < res.rms_px < 2.0 and res.inliers.all()
    assert res.volume_coverage == pytest.approx(1.0)


def test_outlier_click_rejected():
    X, px = _clicks(seed=3)
    px[4] += 80
    res = extrinsics.solve_extrinsics(X, px, K, DIST, SIZE)
    assert not res.inliers[4] and res.inliers.sum() == 29 and res.errors_px[4] > 50


def test_too_few_clicks():
    X, px = _clicks(n=5)
    with pytest.raises(Pop3dError, match="at least 6"):
        extrinsics.solve_extrinsics(X, px, K, DIST, SIZE)


def test_points_from_mocap_uses_sync():
    t = np.arange(1000, dtype=float)
    pts = np.stack([t, 2 * t, np.zeros_like(t)], 1)[:, None, :]
    m = MocapData(["b:bp1"], pts, np.arange(101, 1101), 100.0)
    sync = SyncMap(np.array([0, 300]), np.array([110.0, 1110.0]))
    X = extrinsics.points_from_mocap(m, "b:bp1", sync, np.array([3, 301]))
    np.testing.assert_allclose(X[0], [19.0, 38.0, 0.0])   # mo-cap frame 120 -> row 19
    assert np.isnan(X[1]).all()


def test_correspondence_csv_round_trip(tmp_path):
    X, px = _clicks(n=10)
    p = extrinsics.write_correspondences_csv(tmp_path / "c.csv", px, X, frames=np.arange(10))
    px2, X2, f = extrinsics.read_correspondences_csv(p)
    np.testing.assert_allclose(px2, px)
    np.testing.assert_allclose(X2, X)
    assert f.tolist() == list(range(10))
    (tmp_path / "bad.csv").write_text("u,v,x,y\n1,2,3,4\n")
    with pytest.raises(FormatError, match="z_mm"):
        extrinsics.read_correspondences_csv(tmp_path / "bad.csv")


def test_refine_cameras():
    rng = np.random.default_rng(5)
    cams_true = []
    for ang in (0, 90, 180, 270):
        a = np.radians(ang)
        centre = np.array([2500 * np.cos(a), 2500 * np.sin(a), 1500.0])
        z = -centre / np.linalg.norm(centre)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        cams_true.append(Camera(K, DIST, cv2.Rodrigues(R)[0].ravel(), -R @ centre, SIZE, f"Cam{len(cams_true) + 1}"))
    X = rng.uniform(-600, 600, (60, 3)) + [0, 0, 300]
    fixed = np.zeros(60, bool)
    fixed[:8] = True
    obs = np.stack([c.project(X) for c in cams_true]) + rng.normal(0, 0.5, (4, 60, 2))
    start = [c.with_pose(c.rvec + rng.normal(0, 0.01, 3), c.tvec + rng.normal(0, 20, 3)) for c in cams_true]
    X0 = X + rng.normal(0, 10, X.shape) * (~fixed)[:, None]
    cams, Xr, rms = extrinsics.refine_cameras(start, obs, X0, fixed=fixed)
    for c, t in zip(cams, cams_true):
        assert np.linalg.norm(c.center - t.center) < 5.0
    assert np.all(rms < 1.0)
    assert np.linalg.norm(Xr - X, axis=1).max() < 3.0


def test_cli_extrinsics_and_convert(tmp_path, capsys):
    import json

    from pop3d.calib.formats import read_calibration, write_calibration
    from pop3d.mocap.vicon import write_vicon_csv
    from pop3d.cli import main
    from pop3d.io.calibration import write_sync

    base = Camera(K, DIST, np.zeros(3), np.zeros(3), SIZE, "Cam1")
    write_calibration(tmp_path / "intr.toml", [base])
    X, px = _clicks(seed=7)
    extrinsics.write_correspondences_csv(tmp_path / "pts.csv", px, X)
    assert main(["calibrate", "extrinsics", "--intrinsics", str(tmp_path / "intr.toml"), "--points",
                 str(tmp_path / "pts.csv"), "--out", str(tmp_path / "cam.toml"), "--json",
                 "--plot", str(tmp_path / "e.png")]) == 0
    s = json.loads(capsys.readouterr().out)
    true_c = -cv2.Rodrigues(RVEC)[0].T @ TVEC
    assert np.linalg.norm(np.array(s["center_mm"]) - true_c) < 4 and s["n_inliers"] == 30
    assert (tmp_path / "e.png").stat().st_size > 1000

    # clicks of a marker whose 3D comes from the mo-cap through the sync map
    T = 3000
    rng = np.random.default_rng(8)
    walk = np.cumsum(rng.normal(0, 4, (T, 3)), axis=0) + [0, 0, 400]
    m = MocapData(["bird:bp1"], walk[:, None], np.arange(1, T + 1), 100.0)
    write_vicon_csv(tmp_path / "trial.csv", m)
    sync = SyncMap(np.array([0, 800]), np.array([10.0, 10.0 + 800 * 100 / 30]))
    write_sync(sync, tmp_path / "T-Cam1-SyncArray.p")
    vf = np.linspace(0, 790, 30).astype(int)
    Xc = extrinsics.points_from_mocap(m, "bird:bp1", sync, vf)
    uv, _ = cv2.projectPoints(Xc, RVEC, TVEC, K, DIST)
    uv = uv.reshape(-1, 2) + rng.normal(0, 0.5, (30, 2))
    (tmp_path / "clicks.csv").write_text("frame,u_px,v_px\n" + "".join(f"{f},{u},{v}\n" for f, (u, v) in zip(vf, uv)))
    assert main(["calibrate", "extrinsics", "--intrinsics", str(tmp_path / "intr.toml"), "--clicks",
                 str(tmp_path / "clicks.csv"), "--mocap", str(tmp_path / "trial.csv"), "--marker", "bird:bp1",
                 "--sync", str(tmp_path / "T-Cam1-SyncArray.p"), "--out", str(tmp_path / "cam2.toml"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["rms_px"] < 1.5 and 0 < s["volume_coverage"] <= 1

    assert main(["calibrate", "convert", str(tmp_path / "cam.toml"), str(tmp_path / "CalibrationInfo"),
                 "--prefix", "S01"]) == 0
    assert (tmp_path / "CalibrationInfo" / "S01-Cam1-Extrinsics.p").exists()
    assert main(["calibrate", "convert", str(tmp_path / "CalibrationInfo"), str(tmp_path / "c.mat"),
                 "--size", "3840x2160"]) == 0
    cam = read_calibration(tmp_path / "c.mat", size=SIZE)[0]
    assert np.linalg.norm(cam.center - true_c) < 4
    capsys.readouterr()
    assert main(["calibrate", "extrinsics", "--intrinsics", str(tmp_path / "intr.toml"), "--out",
                 str(tmp_path / "x.toml")]) == 2
    assert "--points" in capsys.readouterr().err


def _ring_cameras():
    out = []
    for ang in (0, 120):
        a = np.radians(ang)
        centre = np.array([2500 * np.cos(a), 2500 * np.sin(a), 1500.0])
        z = -centre / np.linalg.norm(centre)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        out.append(Camera(K, DIST, cv2.Rodrigues(R)[0].ravel(), -R @ centre, SIZE, f"Cam{len(out) + 1}"))
    return out


def test_refine_poses_and_offsets_recovers_pose_and_lag():
    """Moving markers seen by two cameras whose clocks are 7 ms and -4 ms off, 0.5 px noise and
    5 % gross mismatches: poses and time offsets come back together (world fixed by the mo-cap)."""
    rng = np.random.default_rng(3)
    rate, T, M = 100.0, 400, 6
    t = np.arange(T) / rate
    phase = rng.uniform(0, 2 * np.pi, M)
    pts = np.stack([600 * np.cos(1.5 * t[:, None] + phase), 600 * np.sin(1.1 * t[:, None] + phase),
                    300 + 200 * np.sin(2.3 * t[:, None] + phase)], -1)  # (T, M, 3), up to ~1 m/s
    true = _ring_cameras()
    lags_true = [7.0, -4.0]
    obs, start = [], []
    for cam, lag in zip(true, lags_true):
        n = 300
        mf = rng.uniform(5, T - 6, n)
        col = rng.integers(0, M, n)
        X = interpolate_points(pts[:, col], 0, mf + lag * rate / 1e3)[np.arange(n), np.arange(n)]
        px = cam.project(X) + rng.normal(0, 0.5, (n, 2))
        bad = rng.random(n) < 0.05
        px[bad] += rng.uniform(-40, 40, (bad.sum(), 2))
        obs.append(extrinsics.CameraObservations(mf, col, px))
        start.append(cam.with_pose(cam.rvec + rng.normal(0, 0.005, 3), cam.tvec + rng.normal(0, 15, 3)))
    cams, lags, errs = extrinsics.refine_poses_and_offsets(start, obs, pts, 0, rate, [(-20, 20), (-20, 20)])
    for c, tc, lag, lag_t, e in zip(cams, true, lags, lags_true, errs):
        assert np.linalg.norm(c.center - tc.center) < 3.0
        assert _angle_deg(c.rvec, tc.rvec) < 0.05
        assert abs(lag - lag_t) < 0.5
        assert np.median(e) < 1.0
    # the bounds hold: a window that excludes the true lag stops at its edge
    _, lags, _ = extrinsics.refine_poses_and_offsets(start, obs, pts, 0, rate, [(-20, 3), (-20, 20)])
    assert lags[0] <= 3.0 + 1e-6
