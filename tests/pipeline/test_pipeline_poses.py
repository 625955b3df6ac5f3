"""Kabsch fits and poses at video frames."""

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from pop3d.errors import Pop3dError
from pop3d.geometry import rodrigues_to_matrix, rotation_angle
from pop3d.mocap import MocapData
from pop3d.pipeline.kabsch import kabsch
from pop3d.pipeline.poses import fit_poses, poses_at_video_frames
from pop3d.species import default_species
from pop3d.sync import SyncMap

TMPL = np.array([[0, 0, 0], [23.4, 0, 0], [5, 30, 0], [10, 12, 25.0]]) - [9.6, 10.5, 6.25]


def _truth(T, rng):
    R = rodrigues_to_matrix(rng.normal(0, 1, (T, 3)))
    t = rng.normal(0, 500, (T, 3))
    return R, t, np.einsum("tij,mj->tmi", R, TMPL) + t[:, None]


def test_exact_fit_and_three_markers():
    rng = np.random.default_rng(0)
    R, t, meas = _truth(50, rng)
    meas[10:20, 2] = np.nan  # 3 markers left
    meas[30:35, :2] = np.nan  # 2 left -> NaN
    fit = kabsch(TMPL, meas)
    ok = np.ones(50, bool)
    ok[30:35] = False
    assert np.allclose(fit.R[ok], R[ok], atol=1e-10) and np.allclose(fit.t[ok], t[ok], atol=1e-8)
    assert (fit.n_used[10:20] == 3).all() and np.isnan(fit.t[30:35]).all()
    assert np.isnan(fit.residual[30:35]).all() and (fit.residual[ok] < 1e-8).all()
    assert np.allclose(np.linalg.det(fit.R[ok]), 1.0)


def test_collinear_markers_give_nan():
    tmpl = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [5, 7, 3.0]])
    meas = tmpl[None].repeat(2, 0).copy()
    meas[1, 3] = np.nan  # the three left are collinear
    fit = kabsch(tmpl, meas)
    assert np.isfinite(fit.t[0]).all() and np.isnan(fit.t[1]).all()


def test_kabsch_equals_least_squares_fit():
    """Our fit is the exact least-squares rigid fit: pose errors ratio 1.0 (<= 1.2 required)."""
    rng = np.random.default_rng(1)
    R, t, true = _truth(40, rng)
    meas = true + rng.normal(0, 0.3, true.shape)
    fit = kabsch(TMPL, meas)
    for f in range(0, 40, 8):
        def r(x):
            return ((Rotation.from_rotvec(x[:3]).as_matrix() @ TMPL.T).T + x[3:] - meas[f]).ravel()
        x0 = np.r_[Rotation.from_matrix(R[f]).as_rotvec(), t[f]]
        sol = least_squares(r, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
        assert np.allclose(Rotation.from_rotvec(sol.x[:3]).as_matrix(), fit.R[f], atol=1e-8)
        assert np.allclose(sol.x[3:], fit.t[f], atol=1e-6)
    ang = np.degrees(rotation_angle(fit.R, R))
    assert np.sqrt(np.mean(ang**2)) < 2.0  # about 1 degree for 0.3 mm jitter on a 25 mm body


def test_displaced_marker_stands_out():
    """A 3 mm marker displacement gives >= 5x the clean residual's 99th percentile (0.05 mm jitter)."""
    rng = np.random.default_rng(2)
    _, _, true = _truth(5000, rng)
    meas = true + rng.normal(0, 0.05, true.shape)
    p99 = np.percentile(kabsch(TMPL, meas).residual, 99)
    d = rng.normal(size=(5000, 3))
    bad = meas.copy()
    bad[np.arange(5000), rng.integers(0, 4, 5000)] += 3.0 * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert kabsch(TMPL, bad).residual.min() >= 5 * p99


def _mocap(species, birds, T, rng, first=1):
    labels, cols, truth = [], [], {}
    for b in birds:
        for body in species.bodies:
            R = rodrigues_to_matrix(np.cumsum(rng.normal(0, 0.01, (T, 3)), 0))
            t = np.cumsum(rng.normal(0, 1.0, (T, 3)), 0) + [0, 500, 150]
            truth[(b, body.prefix)] = (R, t)
            pts = np.einsum("tij,mj->tmi", R, TMPL) + t[:, None]
            for j, m in enumerate(body.markers):
                labels.append(f"{b}_{m}")
                cols.append(pts[:, j])
    return MocapData(labels, np.stack(cols, 1), np.arange(first, first + T), 100.0, "test.csv"), truth


def test_fit_poses_and_video_interpolation():
    sp = default_species()
    rng = np.random.default_rng(3)
    birds = ["1_0107", "22_0107"]
    mocap, truth = _mocap(sp, birds, 400, rng, first=1)
    mocap.points[100:104, 4] = np.nan  # one head marker of bird 1 (3 left)
    mocap.points[200:210, 4:7] = np.nan  # head gap
    templates = {b: {f"{b}_{m}": TMPL[j] for body in sp.bodies for j, m in enumerate(body.markers)} for b in birds}
    poses = fit_poses(mocap, templates, sp)
    assert poses.R.shape == (400, 2, 2, 3, 3)
    R, t = truth[("1_0107", "hd")]
    assert np.allclose(poses.t[:200, 0, 1], t[:200], atol=1e-8)
    assert (poses.n_markers[100:104, 0, 1] == 3).all()
    assert np.isnan(poses.t[200:210, 0, 1]).all() and np.isfinite(poses.t[200:210, 0, 0]).all()
    # video at 30 fps: mo-cap frame = 11 + video * 10/3 (flashes at video 0 and 90)
    sync = SyncMap(np.array([3, 93]), np.array([11, 311]))
    vp = poses_at_video_frames(poses, sync, n_frames=100)
    assert np.isnan(vp.t[:3]).all() and np.isnan(vp.t[94:]).all()  # outside the flashes
    f = 20
    m = 11 + (f - 3) * 300 / 90
    row = m - 1
    i0, w = int(np.floor(row)), row - np.floor(row)
    Rb, tb = truth[("22_0107", "bp")]
    assert np.allclose(vp.t[f, 1, 0], (1 - w) * tb[i0] + w * tb[i0 + 1], atol=1e-8)
    exp = Rotation.from_matrix(Rb[i0]) * Rotation.from_rotvec(
        w * (Rotation.from_matrix(Rb[i0]).inv() * Rotation.from_matrix(Rb[i0 + 1])).as_rotvec())
    assert np.allclose(vp.R[f, 1, 0], exp.as_matrix(), atol=1e-9)
    # the head gap (rows 200..209 = mo-cap frames 201..210) is not bridged
    gap = (vp.mocap_time > 200) & (vp.mocap_time < 211)
    assert gap.any() and np.isnan(vp.t[gap, 0, 1]).all()
    lin = poses_at_video_frames(poses, sync, n_frames=100, outside="linear")
    assert np.isfinite(lin.t[:3, 0, 0]).all()


def test_interpolation_on_two_threads_equals_one_pass(monkeypatch):
    from pop3d.pipeline import poses as poses_module

    sp = default_species()
    mocap, _ = _mocap(sp, ["1_0107", "22_0107"], 400, np.random.default_rng(4))
    mocap.points[150:170, 0:3] = np.nan  # a gap in the first half, so the halves differ
    poses = fit_poses(mocap, {b: {f"{b}_{m}": TMPL[j] for body in sp.bodies for j, m in enumerate(body.markers)}
                              for b in ["1_0107", "22_0107"]}, sp)
    sync = SyncMap(np.array([3, 93]), np.array([11, 311]))
    one = poses_at_video_frames(poses, sync, n_frames=101)
    monkeypatch.setattr(poses_module, "_THREADED_FRAMES", 8)
    two = poses_at_video_frames(poses, sync, n_frames=101)
    for name in ("R", "t", "residual", "n_markers", "mocap_time"):
        a, b = getattr(one, name), getattr(two, name)
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name
    assert np.isnan(one.t[:, 0]).any() and np.isfinite(one.t[:, 0]).any()


def test_bad_inputs_are_named():
    sp = default_species()
    rng = np.random.default_rng(4)
    mocap, _ = _mocap(sp, ["1_0107"], 20, rng)
    templates = {"1_0107": {m: TMPL[j] for body in sp.bodies for j, m in enumerate(body.markers)}}
    with pytest.raises(Pop3dError, match="no markers of 9_0107_bp"):
        fit_poses(mocap, {"9_0107": templates["1_0107"]}, sp)
    bad = {"1_0107": {k: v for k, v in templates["1_0107"].items() if k != "hd3"}}
    with pytest.raises(Pop3dError, match="no marker 'hd3'"):
        fit_poses(mocap, bad, sp)
    mocap.points[:, 4:] = np.nan
    poses = fit_poses(mocap, templates, sp)
    assert any("1_0107_hd" in p and "all NaN" in p for p in poses.problems)
