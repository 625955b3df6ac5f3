"""The reviewer flag ``detector_3d`` on a hand-made scene: 4 cameras, 2 birds walking.

Annotation errors are flagged; the detector's own mistakes (independent gross
errors, a mirrored bird or a bird taken for another in every camera) are not.
"""

from __future__ import annotations

import json
import math

import numpy as np
from pipeline_rig import rig

from pop3d.qa.detector3d import annotation_test, keypoint_partner
from pop3d.qa.flags import FlagConfig, bird_size_px, detector_errors, detector_flags, gesd_outliers
from pop3d.qa.report import json_ready
from pop3d.species import default_species
from pop3d.synth.detector import correlated_errors

SP = default_species()
KB = np.asarray(SP.keypoint_body)
OFFSETS = {"hd_beak": (100, 0, 60), "hd_nose": (90, 0, 66), "hd_leftEye": (75, 12, 66),
           "hd_rightEye": (75, -12, 66), "bp_leftShoulder": (20, 30, 20),
           "bp_rightShoulder": (20, -30, 20), "bp_topKeel": (40, 0, -20),
           "bp_bottomKeel": (-10, 0, -40), "bp_tail": (-90, 0, 0)}
F, B = 300, 2
CAMS = rig(0.25)                                                       # 960 x 540


def _scene(seed=0, gross=0.03):
    """truth (F, B, K, 3) mm, annotation, predictions (C, F, B, K, 2) px, likelihood."""
    rng = np.random.default_rng(seed)
    off = np.array([OFFSETS[k] for k in SP.keypoint_names], float)
    t = np.arange(F) / 30.0
    centre = np.stack([np.stack([-400 + 600 * b + 150 * np.sin(0.5 * t + b),
                                 700 + 200 * np.cos(0.4 * t), np.full(F, 120.0)], -1) for b in range(B)], 1)
    yaw = 0.8 * t[:, None] + np.arange(B)[None] * 2.0
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.stack([np.stack([c, -s, 0 * c], -1), np.stack([s, c, 0 * c], -1),
                  np.stack([0 * c, 0 * c, 1 + 0 * c], -1)], -2)            # (F, B, 3, 3)
    truth = centre[:, :, None] + np.einsum("fbij,kj->fbki", R, off)
    ann = truth + rng.normal(0, 1.0, truth.shape)
    px = np.stack([cam.project(truth) for cam in CAMS])
    pred = px + rng.normal(0, 0.75, px.shape)
    g = rng.random(pred.shape[:-1]) < gross
    pred[g] += rng.uniform(-30, 30, (g.sum(), 2))
    lik = np.full(pred.shape[:-1], 0.95)
    return truth, ann, px, pred, lik


def _run(ann, pred, lik, posed=None):
    kp = np.arange(len(SP.keypoint_names))
    pts = np.full((F, B, SP.n_points, 3), np.nan)
    pts[:, :, SP.keypoint_point_index] = ann
    size = bird_size_px(pts, CAMS, SP.keypoint_point_index)
    posed = np.ones((F, B, 2), bool) if posed is None else posed
    assert kp.size == ann.shape[2]
    return annotation_test(pred, lik, CAMS, ann, size, SP, posed, FlagConfig())


def test_annotation_errors_are_flagged_detector_errors_are_not():
    truth, ann, px, pred, lik = _scene()
    head = np.flatnonzero(KB == 1)
    ann[50, 0, head] += [30.0, 0, 0]                                   # a wrong head pose
    ann[80, 1, head] += [0, 0, 15.0]
    res = _run(ann, pred, lik)
    assert res.mask[50, 0, 1] and res.mask[80, 1, 1]
    assert res.mask.sum() == 2                                         # 3 % gross errors: no flag
    assert abs(res.score[50, 0, 1] - 30) < 5 and abs(res.score[80, 1, 1] - 15) < 5
    pts = np.full((F, B, SP.n_points, 3), np.nan)
    pts[:, :, SP.keypoint_point_index] = ann
    sigma_px = res.noise * np.nanmedian(bird_size_px(pts, CAMS, SP.keypoint_point_index))
    assert np.allclose(sigma_px, 0.75 * 1.15, rtol=0.3)                 # detector + annotation noise


def test_a_mirrored_bird_in_every_camera_is_not_an_annotation_error():
    truth, ann, px, pred, lik = _scene(seed=1)
    partner = keypoint_partner(SP)
    pred[:, 100:110, 1] = px[:, 100:110, 1][:, :, partner] + np.random.default_rng(2).normal(
        0, 0.75, pred[:, 100:110, 1].shape)
    res = _run(ann, pred, lik)
    assert not res.mask[100:110].any()
    assert res.explained[:, 100:110, 1].sum() >= 40
    # the paper's GESD filter blanks them: the detector disagrees in every camera
    kp = SP.keypoint_point_index
    pts = np.full((F, B, SP.n_points, 3), np.nan)
    pts[:, :, kp] = ann
    size = bird_size_px(pts, CAMS, kp)
    cfg = FlagConfig()
    err, unsure = detector_errors(pred, lik, np.stack([c.project(ann) for c in CAMS]), size, 0.5)
    out = gesd_outliers(err, cfg.alpha, cfg.max_outlier_fraction, [])
    paper = detector_flags(err, unsure, out, KB, 2, np.ones((F, B, 2), bool), cfg)["detector"][0]
    assert paper[100:110, 1].sum() >= 10


def test_a_bird_taken_for_another_is_not_flagged_even_without_its_annotation():
    truth, ann, px, pred, lik = _scene(seed=3)
    pred[:, 130:136, 1] = pred[:, 130:136, 0]                           # bird 1 detected on bird 0
    pred[:, 200:204, 1] = pred[:, 200:204, 0]
    ann[200:204, 0] = np.nan                                           # ... which has no pose there
    posed = np.ones((F, B, 2), bool)
    posed[200:204, 0] = False
    res = _run(ann, pred, lik, posed)
    assert not res.mask.any()
    assert res.elsewhere[200:204, 1].all() and res.summary(SP.keypoint_names)["elsewhere_units"] == 8


def test_correlated_errors_are_alike_in_every_camera():
    truth, ann, px, pred, lik = _scene(seed=4, gross=0.0)
    rng = np.random.default_rng(5)
    xy, mask = correlated_errors(SP, px, np.full(lik.shape, 0.75), rng, rate=0.1)
    per_unit = mask.any(-1)                                            # (C, F, B)
    assert 0.03 < per_unit[0].mean() < 0.3
    assert (per_unit == per_unit[:1]).all()                            # every camera at once
    partner = keypoint_partner(SP)
    dist_self = np.linalg.norm(xy - px, axis=-1)
    hit_partner = np.linalg.norm(xy - px[:, :, :, partner], axis=-1) < 4
    hit_other = np.linalg.norm(xy - px[:, :, ::-1], axis=-1) < 4
    assert (hit_partner | hit_other)[mask].all() and np.median(dist_self[mask]) > 4
    assert hit_partner[mask].any() and hit_other[mask].any()


def test_report_values_are_strict_json():
    rep = json_ready({"a": float("nan"), "b": [np.float32(1.5), np.inf], "c": np.array([1, 2]),
                      "d": {"e": np.int64(3)}})
    assert rep == {"a": None, "b": [1.5, None], "c": [1, 2], "d": {"e": 3}}
    json.dumps(rep, allow_nan=False)
    assert not math.isnan(json.loads(json.dumps(rep))["b"][0])


def test_nothing_to_test_is_no_flag_and_no_crash():
    truth, ann, px, pred, lik = _scene(seed=6)
    res = _run(ann, np.full_like(pred, np.nan), np.full_like(lik, np.nan))
    assert not res.mask.any() and np.isnan(res.distance).all() and np.isnan(res.noise).all()
    json.dumps(json_ready(res.summary(SP.keypoint_names)), allow_nan=False)


def test_robust_triangulation_matches_the_pipeline_dlt_per_view_subset():
    """The per-view normal matrices give the pipeline's DLT (pop3d.pipeline.triangulate) for all
    views, for every subset, and reject a gross view: same points to 1e-9 mm, same inliers."""
    from pop3d.lens import lens_of, undistort
    from pop3d.pipeline.triangulate import _linear, _normaliser
    from pop3d.qa.detector3d import robust_triangulation

    rng = np.random.default_rng(5)
    N = 2000
    X = np.stack([rng.uniform(-600, 600, N), rng.uniform(300, 1200, N), rng.uniform(0, 300, N)], -1)
    px = np.stack([cam.project(X) for cam in CAMS]) + rng.normal(0, 0.5, (len(CAMS), N, 2))
    px[rng.random((len(CAMS), N)) < 0.15] = np.nan                      # missing views
    gross = np.zeros((len(CAMS), N), bool)
    gross[0, :200] = True
    px[0, :200] += 80.0                                                  # one view far off
    sigma = np.full((len(CAMS), N), 0.5)
    got, inl, z = robust_triangulation(px, sigma, CAMS, 3.5)
    lenses = [lens_of(c) for c in CAMS]
    obs = np.isfinite(px).all(-1)
    nxy = np.stack([undistort(ln, p) for ln, p in zip(lenses, px)])
    centre, scale = _normaliser(lenses)
    want = _linear(nxy, inl, lenses, centre, scale)                       # the pipeline's DLT, final views
    ok = np.isfinite(got).all(-1)
    assert ok.mean() > 0.9
    np.testing.assert_allclose(got[ok], want[ok], atol=1e-9)
    assert not (inl & gross).any() and (inl == (obs & ~gross))[:, ok].mean() > 0.99
    assert np.median(np.linalg.norm(got[ok] - X[ok], axis=-1)) < 6.0    # mm (0.5 px noise; the 80 px view: 100s)
    assert np.isfinite(z[inl]).all() and (z[inl] <= 3.5).all()
