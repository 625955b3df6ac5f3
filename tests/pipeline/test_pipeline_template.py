"""Keypoint template solve: accuracy, calibrated uncertainty, bad input."""

import numpy as np
import pytest
from pipeline_rig import cv_project, rig

from pop3d.geometry import rodrigues_to_matrix
from pop3d.pipeline.kabsch import kabsch
from pop3d.pipeline.template import CHI2_3_90, body_noise, read_template_json, solve_templates, write_template_json

KB = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0])  # head x4, backpack x5 (pigeon annotation order)


@pytest.fixture(scope="module")
def cams():
    return rig()


def simulate(cams, seed, n_frames=5, B=3, sigma=2.0, jitter=0.3, T=300):
    """Clicks (sigma px, where inside the image) and poses fitted to jittered markers."""
    rng = np.random.default_rng(seed)
    K = len(KB)
    mk = rng.normal(0, 15, (B, 2, 4, 3))
    kp = np.where(KB[None, :, None] == 1, rng.normal(0, 25, (B, K, 3)), rng.normal(0, 70, (B, K, 3)))
    R = rodrigues_to_matrix(rng.normal(0, 1.0, (T, B, 2, 3)))
    t = np.stack([rng.uniform(-700, 700, (T, B, 2)), rng.uniform(0, 1400, (T, B, 2)),
                  rng.uniform(100, 250, (T, B, 2))], -1)
    meas = np.einsum("tbjik,bjmk->tbjmi", R, mk) + t[:, :, :, None] + rng.normal(0, jitter, (T, B, 2, 4, 3))
    Rf, tf = np.empty_like(R), np.empty_like(t)
    res, nu = np.empty((T, B, 2)), np.empty((T, B, 2), int)
    for b in range(B):
        for j in range(2):
            f = kabsch(mk[b, j], meas[:, b, j])
            Rf[:, b, j], tf[:, b, j], res[:, b, j], nu[:, b, j] = f.R, f.t, f.residual, f.n_used
    X = np.einsum("tbkij,bkj->tbki", R[:n_frames][:, :, KB], kp) + t[:n_frames][:, :, KB]
    clicks = np.full((len(cams), n_frames, B, K, 2), np.nan)
    for c, cam in enumerate(cams):
        p = cv_project(cam, X.reshape(-1, 3)).reshape(n_frames, B, K, 2)
        W, H = cam.size
        inside = (p[..., 0] >= 0) & (p[..., 0] <= W) & (p[..., 1] >= 0) & (p[..., 1] <= H)
        clicks[c] = np.where(inside[..., None], p + rng.normal(0, sigma, p.shape), np.nan)
    return clicks, Rf[:n_frames], tf[:n_frames], body_noise(mk, res, nu), kp


@pytest.mark.parametrize("n_frames, limit", [(5, 2.0), (10, 1.5)])
def test_accuracy_and_coverage_over_20_seeds(cams, n_frames, limit):
    err, d2 = [], []
    for seed in range(20):
        clicks, R, t, noise, truth = simulate(cams, seed, n_frames)
        sol = solve_templates(clicks, R, t, KB, cams, noise)
        err.append(np.linalg.norm(sol.points - truth, axis=-1))
        d2.append(sol.mahalanobis2(truth))
    err, d2 = np.array(err), np.array(d2)
    rmse = np.sqrt(np.nanmean(err**2, axis=(0, 1)))  # per keypoint
    assert (rmse <= limit).all(), rmse
    cover = np.nanmean(d2 <= CHI2_3_90)
    assert 0.85 <= cover <= 0.95, cover
    assert np.isfinite(err).mean() > 0.95


def test_exact_clicks_give_exact_template(cams):
    clicks, R, t, noise, truth = simulate(cams, 1, 5, sigma=0.0, jitter=0.0)
    sol = solve_templates(clicks, R, t, KB, cams, noise, sigma_click_px=0.5)
    assert np.nanmax(np.abs(sol.points - truth)) < 1e-4
    assert not sol.disagreeing


def test_bad_click_is_reported_and_left_out(cams):
    clicks, R, t, noise, truth = simulate(cams, 2, 5)
    c = int(np.flatnonzero(np.isfinite(clicks[:, 2, 0, 0, 0]))[0])
    clicks[c, 2, 0, 0] += [40.0, -30.0]
    sol = solve_templates(clicks, R, t, KB, cams, noise, birds=["a", "b", "c"], keypoints=[str(k) for k in KB])
    assert any(d["bird"] == "a" and d["frame"] == 2 and d["residual_px"] > 20 for d in sol.disagreeing)
    assert not sol.used[c, 2, 0, 0]
    assert np.linalg.norm(sol.points[0, 0] - truth[0, 0]) < 4.0
    assert any("disagrees" in p for p in sol.problems)


def test_one_view_only_is_not_placed(cams):
    clicks, R, t, noise, _ = simulate(cams, 3, 5)
    clicks[:, :, 1, 2] = np.nan
    clicks[0, 0, 1, 2] = [1000.0, 800.0]  # one click in one view of one frame
    clicks[:, :, 2, 3] = np.nan  # never clicked: silently absent
    sol = solve_templates(clicks, R, t, KB, cams, noise, birds=["a", "b", "c"], keypoints=list("012345678"))
    assert np.isnan(sol.points[1, 2]).all() and np.isnan(sol.points[2, 3]).all()
    assert any(p.startswith("b 2: clicked in one view of one frame only") for p in sol.problems)
    assert not any(p.startswith("c 3") for p in sol.problems)


def test_missing_pose_frames_are_ignored(cams):
    clicks, R, t, noise, truth = simulate(cams, 4, 6)
    R[0, 0, 1] = np.nan
    t[0, 0, 1] = np.nan
    sol = solve_templates(clicks, R, t, KB, cams, noise)
    assert not sol.used[:, 0, 0, :4].any()
    assert np.nanmax(np.linalg.norm(sol.points[0, :4] - truth[0, :4], axis=-1)) < 6.0


def test_json_round_trip(cams, tmp_path):
    clicks, R, t, noise, _ = simulate(cams, 5, 5)
    names = ["hd_beak", "hd_nose", "hd_leftEye", "hd_rightEye", "bp_leftShoulder", "bp_rightShoulder",
             "bp_topKeel", "bp_bottomKeel", "bp_tail"]
    sol = solve_templates(clicks, R, t, KB, cams, noise)
    p = write_template_json(tmp_path / "b.template.json", "b", names, sol, 1)
    back = read_template_json(p)
    for k, n in enumerate(names):
        if np.isfinite(sol.points[1, k]).all():
            assert np.allclose(back[n], sol.points[1, k])
