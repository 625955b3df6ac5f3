"""Flag rules on hand-made arrays (no synthesis)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from pop3d.qa.flags import (FLAG_COLUMNS, FlagConfig, bird_size_px,
                            detector_errors, detector_flags, flag_rows, gap_flags, gesd_outliers,
                            marker_distance_flags, motion_flags, residual_flags)
from pop3d.qa.mocapqa import marker_distance_deviation
from pop3d.qa.report import filtered_points2d
from pop3d.species import default_species

SP = default_species()
KB = np.asarray(SP.keypoint_body)            # 0 = bp, 1 = hd
K = KB.size


def _errors(C=4, F=400, B=2, seed=0, gross=0.03):
    rng = np.random.default_rng(seed)
    err = np.abs(rng.normal(0.05, 0.02, (C, F, B, K)))
    g = rng.random(err.shape) < gross
    err[g] += rng.uniform(0.5, 2.0, g.sum())
    return err, g


def test_agreement_rule_needs_two_cameras():
    cfg = FlagConfig()
    err, _ = _errors(gross=0.0)
    head = np.flatnonzero(KB == 1)
    err[0, 10, 0, head[:2]] = 3.0                 # one camera, two keypoints: no flag
    err[:2, 20, 1, head[:3]] = 3.0                # two cameras agree: flag
    out = gesd_outliers(err, cfg.alpha, cfg.max_outlier_fraction, [])
    posed = np.ones((400, 2, 2), bool)
    res = detector_flags(err, np.zeros(err.shape, bool), out, KB, 2, posed, cfg)
    mask, score = res["detector"]
    assert mask[20, 1, 1] and not mask[10, 0, 1]
    assert mask.sum() == 1 and score[20, 1, 1] > 1.0
    one = detector_flags(err, np.zeros(err.shape, bool), out, KB, 2, posed,
                         FlagConfig(min_cameras=1))["detector"][0]
    assert one[10, 0, 1] and one[20, 1, 1]


def test_gesd_outliers_are_those_of_each_series_alone_in_camera_keypoint_order(monkeypatch):
    """The series are tested on threads: the mask is each series' own GESD, and the problems
    come in camera, keypoint order whatever thread finished first."""
    import pop3d.qa.flags as flags
    from pop3d.qa.gesd import gesd

    cfg = FlagConfig()
    err, _ = _errors(C=3, F=500, seed=4)
    err[1, :, :, 2] = np.nan
    err[1, :4, 0, 2] = 0.1                                # 4 tested: skipped, reported
    err[0, :, :, 5] = np.nan
    err[0, :7, 1, 5] = 0.2                                # 7 tested: skipped, reported (first)
    problems: list = []
    out = gesd_outliers(err, cfg.alpha, cfg.max_outlier_fraction, problems, (["A", "B", "C"], SP.keypoint_names))
    assert problems == [f"A/{SP.keypoint_names[5]}: only 7 tested predictions, GESD skipped",
                        f"B/{SP.keypoint_names[2]}: only 4 tested predictions, GESD skipped"]
    for c in range(3):
        for k in range(K):
            x = err[c, :, :, k].ravel()
            want = np.zeros(x.size, bool)
            if np.isfinite(x).sum() >= 10:
                want[gesd(x, max_outliers=int(cfg.max_outlier_fraction * np.isfinite(x).sum()),
                          alpha=cfg.alpha).outliers] = True
                want &= x > np.nanmedian(x)
            assert np.array_equal(out[c, :, :, k].ravel(), want), (c, k)
    assert out.sum() > 50
    monkeypatch.setattr(flags, "GESD_THREADS", 1)
    assert np.array_equal(gesd_outliers(err, cfg.alpha, cfg.max_outlier_fraction, []), out)


def test_independent_gross_errors_rarely_agree():
    cfg = FlagConfig()
    err, _ = _errors(F=3000, seed=1)
    out = gesd_outliers(err, cfg.alpha, cfg.max_outlier_fraction, [])
    posed = np.ones((3000, 2, 2), bool)
    det = detector_flags(err, np.zeros(err.shape, bool), out, KB, 2, posed, cfg)["detector"][0]
    single = ((np.einsum("cfbk,kn->cfbn", out.astype(int),
                         (KB[:, None] == np.arange(2)).astype(int)) >= 2).any(0))
    assert single.sum() > 20 * max(det.sum(), 1)          # the one-camera rule fires by chance
    assert det.sum() <= 3


def test_low_likelihood_is_reported_not_silently_passed():
    cfg = FlagConfig()
    err, _ = _errors(gross=0.0)
    lik = np.full(err.shape, 0.95)
    lik[:, 30, 0] = 0.1                                   # unsure everywhere in frame 30, bird 0
    pred = np.zeros(err.shape + (2,))
    prop = pred.copy()
    prop[..., 0] = err                                    # error = err px with size 1
    e, unsure = detector_errors(pred, lik, prop, np.ones(err.shape[:3]), cfg.likelihood_threshold)
    assert np.isnan(e[:, 30, 0]).all() and unsure[:, 30, 0].all()
    out = gesd_outliers(e, cfg.alpha, cfg.max_outlier_fraction, [])
    res = detector_flags(e, unsure, out, KB, 2, np.ones((400, 2, 2), bool), cfg)
    low, score = res["low_likelihood"]
    assert low[30, 0].all() and low.sum() == 2 and np.allclose(score[30, 0], 1.0)


def test_residual_marker_distance_gap_and_motion():
    rng = np.random.default_rng(3)
    res = np.abs(rng.normal(0.35, 0.08, (500, 2, 2)))
    res[[40, 41], 1, 0] = 4.0
    m, score = residual_flags(res, 0.05, 0.2, [])
    assert m[40, 1, 0] and m[41, 1, 0] and m.sum() <= 3
    tmpl = np.array([[0, 0, 0], [30, 0, 0], [0, 20, 0], [5, 5, 25.0]])
    meas = np.repeat(tmpl[None], 3, 0) + 100
    meas[1, [0, 1]] = meas[1, [1, 0]]                      # a label swap
    dev = marker_distance_deviation(tmpl, meas)
    assert dev[0] < 1e-9 and dev[1] > 10
    mm, _ = marker_distance_flags(dev[:, None, None], 3.0)
    assert mm[:, 0, 0].tolist() == [False, True, False]
    miss = np.zeros((10, 1, 2), bool)
    miss[2:5, 0, 1] = True
    g, gs = gap_flags(miss)
    assert g.sum() == 3 and (gs[2:5, 0, 1] == 3).all()
    pts = np.zeros((20, 1, SP.n_points, 3)) + np.arange(SP.n_points)[None, None, :, None] * [1, 2, 3]
    pts = pts + np.arange(20)[:, None, None, None] * [1.0, 0, 0]      # 30 mm/s walk
    pts[10, 0, SP.body_point_index(0)] += [400.0, 0, 0]              # 12 m/s jump, one frame
    mo = motion_flags(pts, SP, FlagConfig())
    assert mo["speed"][0][:, 0, 0].tolist() == [f == 10 for f in range(20)]
    assert not mo["speed"][0][:, 0, 1].any() and not mo["angular_speed"][0].any()


def test_flag_rows_and_filtering():
    mask = np.zeros((5, 2, 2), bool)
    mask[3, 1, 0] = True
    rows = flag_rows({"detector": (mask, np.full(mask.shape, 0.5)),
                      "gap": (np.zeros_like(mask), np.zeros(mask.shape))}, ["a", "b"], ["bp", "hd"])
    assert list(rows.columns) == FLAG_COLUMNS and len(rows) == 1
    assert rows.iloc[0].to_dict() == {"frame": 3, "bird": "b", "body_part": "bp", "reason": "detector",
                                      "score": 0.5}
    p2 = np.ones((2, 5, 2, SP.n_points, 2))
    filt = filtered_points2d(p2, {"detector": mask, "gap": ~mask}, SP)
    gone = np.isnan(filt[:, 3, 1, :, 0])
    assert gone[:, SP.body_point_index("bp")].all() and not gone[:, SP.body_point_index("hd")].any()
    assert np.isfinite(filt[:, :3]).all()                   # gaps are not "filtered"
    assert isinstance(flag_rows({}, [], []), pd.DataFrame)


def test_bird_size_scales_with_distance():
    from pop3d.camera import Camera
    cam = Camera(np.array([[2600.0, 0, 1919.5], [0, 2600, 1079.5], [0, 0, 1]]), np.zeros(5),
                 np.zeros(3), np.zeros(3), (3840, 2160), "Cam1")
    pts = np.zeros((2, 1, SP.n_points, 3))
    kp = SP.keypoint_point_index
    pts[:, :, kp] = np.random.default_rng(0).normal(0, 50, (1, 1, kp.size, 3))
    pts[0, ..., 2] += 2000
    pts[1, ..., 2] += 4000
    s = bird_size_px(pts, [cam], kp)
    assert abs(s[0, 0, 0] / s[0, 1, 0] - 2.0) < 0.05


def test_rigidity_report_finds_a_slipped_harness():
    from pop3d.qa.rigidity import rigidity_report, suggest_split

    rng = np.random.default_rng(4)
    err = np.abs(rng.normal(0.05, 0.01, (4, 9000, 2, K)))
    tail = SP.keypoint_names.index("bp_tail")
    err[:, 5400:, 1, tail] += 0.2                       # bird 1's tail template is off after frame 5400
    rep = rigidity_report(err, SP.keypoint_names, block_frames=900)
    assert rep.median.shape == (10, 2, K)
    s = rep.summary(["a", "b"])
    assert s["bp_tail"]["best_split"]["b"]["frame"] == 5400
    assert s["bp_tail"]["best_split"]["b"]["gain"] > 0.9
    assert s["bp_tail"]["best_split"]["a"]["gain"] < 0.6
    assert suggest_split([np.nan, 1.0, 2.0]) == (None, 0.0)


def test_too_few_values_for_gesd_is_reported():
    err = np.full((1, 50, 1, K), np.nan)
    err[0, :5, 0, 0] = [0.1, 0.2, 0.1, 5.0, 0.1]
    err[0, :, 0, 1] = np.abs(np.random.default_rng(0).normal(0.05, 0.01, 50))
    err[0, 7, 0, 1] = 3.0
    problems = []
    out = gesd_outliers(err, 0.05, 0.2, problems, (["Cam1"], SP.keypoint_names))
    assert problems == [f"Cam1/{SP.keypoint_names[0]}: only 5 tested predictions, GESD skipped"]
    assert not out[..., 0].any() and out[0, 7, 0, 1]
