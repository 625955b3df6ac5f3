"""All cameras' poses, time offsets and clock drifts refined together on mo-cap markers."""

import cv2
import numpy as np
import pytest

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



def _observe(cam, pts, rng, lag_ms, drift_ppm, n=3000, rate=100.0, time_jitter_ms=0.0):
    """n observations of random markers, 0.4 px noise; each 0.5 s stretch seen ``time_jitter_ms`` (sd)
    off the camera's clock (errors correlated over a stretch, as a marker finder's are)."""
    T, M = pts.shape[:2]
    mf = np.sort(rng.uniform(5, T - 6, n))
    col = rng.integers(0, M, n)
    jitter = rng.normal(0, time_jitter_ms, int(T / (0.5 * rate)) + 1)[(mf // (0.5 * rate)).astype(int)]
    shift = (lag_ms + jitter) * rate / 1e3 + drift_ppm * 1e-6 * (mf - mf.mean())
    X = interpolate_points(pts[:, col], 0, mf + shift)[np.arange(n), np.arange(n)]
    return extrinsics.CameraObservations(mf, col, cam.project(X) + rng.normal(0, 0.4, (n, 2)))


def test_independent_errors_leave_the_stated_sigmas_as_the_jacobian_gives_them():
    """Independent pixel noise: the per-second offsets scatter as predicted (inflation near 1)."""
    from pop3d.calib.posetime import fit_pose_time

    rng = np.random.default_rng(3)
    pts, cam = _walk(), _cameras()[0]
    fit = fit_pose_time(cam, _observe(cam, pts, rng, 2.0, 40.0), pts, 0, 100.0, (-20, 20), (-200, 200))
    assert fit.n_blocks >= 30 and 1.0 <= fit.inflation < 1.6
    assert abs(fit.drift_ppm - 40.0) < 3 * fit.drift_sd_ppm and abs(fit.lag_ms - 2.0) < 3 * fit.lag_sd_ms


def test_errors_correlated_over_stretches_widen_the_stated_sigmas():
    """Each half second off the clock by its own 3 ms: the Jacobian alone would state the drift and the
    offset several times too well; scaled by the per-second offsets' scatter, the 1-sigma covers the
    error over 12 recordings (|z| below 3 on all, rms z below 1.6)."""
    from pop3d.calib.posetime import fit_pose_time

    pts, cam = _walk(seconds=20.0), _cameras()[1]
    z, infl = [], []
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        o = _observe(cam, pts, rng, -1.0, -30.0, n=2000, time_jitter_ms=3.0)
        fit = fit_pose_time(cam, o, pts, 0, 100.0, (-20, 20), (-200, 200))
        z.append((fit.drift_ppm + 30.0) / fit.drift_sd_ppm)
        infl.append(fit.inflation)
    assert min(infl) > 4.0
    assert np.max(np.abs(z)) < 3.0 and np.sqrt(np.mean(np.square(z))) < 1.6, z


def test_markers_drift_combined_with_the_flashes_and_kept_inside_their_edges():
    """The drift assemble keeps: the markers' and the flashes' (their edges with the clocks' prior) weighed
    by their 1-sigmas, never outside the drifts the LED edges allow; the markers' alone when they are sharp,
    the flashes' alone when the markers end at the clocks' bound."""
    from dataclasses import replace

    from pop3d.assemble.joint import _marker_drift
    from pop3d.assemble.steps import Limits, sync_on_signal
    from pop3d.calib.posetime import PoseTimeFit
    from test_ledsync_edges import clocks_for, mocap_import, signal

    c = clocks_for(31, 60.0)
    res, _ = sync_on_signal(signal(c), c.video_fps, "Cam1", mocap_import(c), Limits())
    lo, hi = (x - res.drift_ppm for x in res.edge_fit.drift_range_ppm)  # relative to the flashes' drift
    bounds = (-200.0 - res.drift_ppm, 200.0 - res.drift_ppm)
    fit = PoseTimeFit(_cameras()[0], 0.0, 0.5 * hi, np.zeros(0), 0.0, drift_sd_ppm=3.0)
    d, sd = _marker_drift(fit, res, bounds)
    w = res.drift_sd_ppm ** 2 / (res.drift_sd_ppm ** 2 + 9.0)
    assert d == pytest.approx(w * 0.5 * hi) and sd < 3.0 and w > 0.95  # sharp markers decide
    d, sd = _marker_drift(replace(fit, drift_ppm=0.5 * hi, drift_sd_ppm=1e3), res, bounds)
    assert abs(d) < 0.01 * hi and sd == pytest.approx(res.drift_sd_ppm, rel=1e-3)  # loose ones hardly move it
    d, _ = _marker_drift(replace(fit, drift_ppm=hi + 40.0), res, bounds)
    assert d == pytest.approx(hi)  # outside what the edges allow: held at their bound
    d, sd = _marker_drift(replace(fit, drift_ppm=bounds[1]), res, bounds)
    assert d == 0.0 and sd == pytest.approx(res.drift_sd_ppm)  # at the clocks' bound: no measure


def _clicks_and_own_pose(cam, rng, n=30, mis_click=False):
    """``n`` markers over the floor, clicked with 1 px noise (one 30 px off with ``mis_click``), and the pose
    fitted on those clicks alone (LM from the truth, without the mis-click, as the robust fit leaves it out)."""
    X = np.c_[rng.uniform(-700, 700, (n, 2)), rng.uniform(0, 300, n)]
    px = cam.project(X) + rng.normal(0, 1.0, (n, 2))
    if mis_click:
        px[0] += 30.0
    use = slice(1 if mis_click else 0, None)
    rvec, tvec = cv2.solvePnPRefineLM(X[use], px[use], cam.K, cam.dist, cam.rvec.reshape(3, 1).copy(),
                                      cam.tvec.reshape(3, 1).copy())
    return X, px, cam.with_pose(rvec.ravel(), tvec.ravel())


def _errors(cam, X, px):
    return np.linalg.norm(cam.project(X) - px, axis=1)


def test_clicks_misfit_is_a_chi_square_of_the_pose_when_both_poses_are_right():
    from pop3d.assemble.joint import CLICKS_CHI2_LIMIT, clicks_misfit, markers_disagree

    cam = _cameras()[0]
    rng = np.random.default_rng(11)
    stats = []
    for k in range(300):
        X, px, own = _clicks_and_own_pose(cam, rng, mis_click=k % 3 == 0)
        chi2, n = clicks_misfit(_errors(own, X, px), _errors(cam, X, px))  # the refined pose: the truth
        assert n >= 27 and not markers_disagree(chi2, n)
        stats.append(chi2)
    stats = np.asarray(stats)
    assert 4.5 < stats.mean() < 7.5 and np.all(stats > -1e-6)  # chi-square with 6 degrees of freedom: mean 6
    assert np.mean(stats > CLICKS_CHI2_LIMIT) <= 0.01
    assert clicks_misfit([1.0, 2.0, np.nan], [1.5, 2.5, 3.0]) == (0.0, 2)  # 2 clicks cannot judge a pose


def test_clicks_misfit_catches_a_pose_turned_about_the_birds_it_was_refined_on():
    """A pose refined on markers found in one patch of the image (a bird that stays there) and on wrong blobs
    elsewhere (markers too small to see): turned about that patch, with the centre moved 73 mm along (the
    failure seen on a 1280x720 session). The clicks over the whole floor show it."""
    from pop3d.assemble.joint import CLICKS_CHI2_LIMIT, clicks_misfit, markers_disagree

    cam = _cameras()[0]
    rng = np.random.default_rng(12)
    X, px, own = _clicks_and_own_pose(cam, rng)
    patch = np.array([300.0, -200.0, 150.0])  # where the markers found were
    turn = cv2.Rodrigues(np.radians(1.45) * np.array([0.0, 0.0, 1.0]))[0]  # about the world's vertical
    R = cam.R @ turn.T
    centre = patch + turn @ (cam.center - patch)
    turned = cam.with_pose(cv2.Rodrigues(R)[0].ravel(), -R @ centre)
    assert np.linalg.norm(turned.project(patch[None]) - cam.project(patch[None])) < 0.5  # the patch agrees
    assert 60.0 < np.linalg.norm(turned.center - cam.center) < 90.0
    chi2, n = clicks_misfit(_errors(own, X, px), _errors(turned, X, px))
    assert chi2 > 5 * CLICKS_CHI2_LIMIT and markers_disagree(chi2, n)
    # significant but below the clicks' own scatter per click (a 4K camera whose markers' world shift leaves
    # it a little off the clicks: 23.0 over 30) keeps the markers; material with few clicks does not
    assert not markers_disagree(23.0, 30) and markers_disagree(25.0, 20) and not markers_disagree(20.0, 10)


def _markers_at_their_frames(cam, pts, rng, n=2000):
    """(observations of :func:`_observe` on the camera's own clock, their markers' world positions (n, 3) mm)."""
    o = _observe(cam, pts, rng, 0.0, 0.0, n=n)
    idx = np.arange(o.columns.size)
    return o, interpolate_points(pts[:, o.columns], 0, o.mocap_frames)[idx, idx]


def test_errors_persisting_per_marker_widen_the_stated_centre_sigma():
    """Each marker seen 0.6 px off in its own direction throughout (a finder's bias that persists with the
    view), 0.2 px noise: the Jacobian alone states the centre several times too well; the cluster-robust
    1-sigma (a cluster per marker) covers the error over 12 recordings (error / 1-sigma below 3.5 on all, its
    rms below 1.6, against 3.2 for the Jacobian's; for a 3D error the rms of error / 1-sigma is 1 when the
    1-sigma is right, and 16 clusters give a rough one)."""
    from pop3d.calib.posetime import centre_sd_clustered, fit_pose_time

    pts, cam = _walk(seconds=10.0, markers=16), _cameras()[0]
    ratio, naive = [], []
    for seed in range(12):
        rng = np.random.default_rng(200 + seed)
        o, X = _markers_at_their_frames(cam, pts, rng)
        bias = rng.normal(0, 0.6, (pts.shape[1], 2))
        o = extrinsics.CameraObservations(o.mocap_frames, o.columns,
                                          cam.project(X) + bias[o.columns] + rng.normal(0, 0.2, o.px.shape))
        fit = fit_pose_time(cam, o, pts, 0, 100.0, (-20, 20))
        err = np.linalg.norm(fit.camera.center - cam.center)
        ratio.append(err / fit.centre_sd_mm)
        naive.append(err / centre_sd_clustered(fit.camera, X, o.px, o.columns)[0])
    assert np.sqrt(np.mean(np.square(naive))) > 2.5  # the Jacobian alone: several times too sure
    assert np.max(ratio) < 3.5 and np.sqrt(np.mean(np.square(ratio))) < 1.6, ratio  # 16 clusters: rough


def test_group_weights_follow_each_groups_scatter():
    from pop3d.calib.posetime import GROUP_MIN, group_weights

    rng = np.random.default_rng(4)
    sig = np.r_[np.full(3000, 0.25), np.full(1000, 1.0), np.full(GROUP_MIN - 1, 5.0)]
    groups = np.r_[np.full(3000, 1), np.full(1000, 0), np.full(GROUP_MIN - 1, 2)]
    e = np.linalg.norm(rng.normal(0, 1, (sig.size, 2)) * sig[:, None], axis=1)
    w = group_weights(e, groups)
    assert abs(w[0] - 1.0) < 0.05 and abs(w[3000] - 0.25) < 0.03  # a typical one weighs 1, clicks by their scatter
    assert np.all(w[-(GROUP_MIN - 1):] == w[-1]) and w[3000] < w[-1] < w[0]  # too few: the pooled scatter


def test_observations_weighed_by_their_groups_precision_pose_the_camera_better():
    """Half the markers found to 0.2 px, half (smaller balls) to 1 px: weighed by each group's scatter (seen in
    the residuals), the centre comes closer than with every observation alike (least squares weighs each
    by its precision; the robust loss alone does not, 1 px is within its scale)."""
    from pop3d.calib.posetime import fit_pose_time

    pts, cam = _walk(seconds=10.0, markers=16), _cameras()[0]
    plain, weighed = [], []
    for seed in range(8):
        rng = np.random.default_rng(300 + seed)
        o, X = _markers_at_their_frames(cam, pts, rng)
        noisy = o.columns >= 8
        px = cam.project(X) + rng.normal(0, 1.0, o.px.shape) * np.where(noisy, 1.0, 0.2)[:, None]
        groups = np.where(noisy, 2, 1)
        for out, g in ((plain, None), (weighed, groups)):
            fit = fit_pose_time(cam, extrinsics.CameraObservations(o.mocap_frames, o.columns, px, g), pts, 0,
                                100.0, (-20, 20))
            out.append(np.linalg.norm(fit.camera.center - cam.center))
    assert np.mean(weighed) < 0.7 * np.mean(plain), (plain, weighed)
