"""Gap statistics and filling on arrays."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.errors import Pop3dError
from pop3d.qa.gaps import (HYBRID, LINEAR, MEASURED, MISSING, SPLINE, fill_gaps, gap_runs,
                           gap_statistics)
from pop3d.species import default_species

SP = default_species()


def _smooth_points(F=200, B=2, seed=0):
    """Smooth random trajectories (F, B, P, 3) mm."""
    rng = np.random.default_rng(seed)
    t = np.arange(F)[:, None, None, None]
    P = SP.n_points
    amp = rng.uniform(20, 80, (1, B, P, 3))
    freq = rng.uniform(0.01, 0.04, (1, B, P, 3))
    phase = rng.uniform(0, 6, (1, B, P, 3))
    return amp * np.sin(freq * t + phase) + rng.uniform(-500, 500, (1, B, P, 3))


def _blank(points, f0, f1, bird, body):
    idx = SP.body_point_index(body)
    points[f0:f1, bird, idx] = np.nan


def test_gap_runs_vectorised():
    m = np.array([[1, 0], [1, 0], [0, 1], [1, 1], [0, 0], [0, 1]], dtype=bool)
    s, a, n = gap_runs(m)
    assert list(zip(s, a, n)) == [(0, 0, 2), (0, 3, 1), (1, 2, 2), (1, 5, 1)]


def test_gap_statistics_categories():
    pts = _smooth_points(100)
    _blank(pts, 10, 11, 0, 0)          # 1 frame, body
    _blank(pts, 20, 50, 0, 0)          # 30 frames
    _blank(pts, 60, 91, 0, 1)          # 31 frames, head
    _blank(pts, 95, 100, 1, 1)         # 5 frames at the end
    st = gap_statistics(pts, SP, ["a", "b"])
    np.testing.assert_array_equal(st.counts[0, 0], [1, 1, 0])
    np.testing.assert_array_equal(st.counts[0, 1], [0, 0, 1])
    np.testing.assert_array_equal(st.counts[1, 1], [0, 1, 0])
    np.testing.assert_array_equal(st.frames[0, 0], [1, 30, 0])
    assert st.edge[1, 1] == 1 and st.edge[0, 0] == 0
    rows = st.rows()
    total = [r for r in rows if r["bird"] == "overall" and r["body"] == "all"][0]
    assert (total["gaps_1"], total["gaps_2-30"], total["gaps_>30"]) == (1, 2, 1)
    assert total["missing_percent"] == pytest.approx(100 * (1 + 30 + 31 + 5) / 400)
    assert "2-30" in st.table()


def test_one_missing_point_is_not_a_body_gap():
    pts = _smooth_points(50)
    pts[5, 0, 0] = np.nan               # one marker only
    assert gap_statistics(pts, SP, ["a", "b"]).counts.sum() == 0


def test_linear_and_spline_fill_and_codes():
    truth = _smooth_points(300)
    pts = truth.copy()
    _blank(pts, 100, 140, 0, 0)
    _blank(pts, 0, 10, 1, 1)            # edge gap: never filled
    lin = fill_gaps(pts, "linear")
    spl = fill_gaps(pts, "spline")
    idx = SP.body_point_index(0)
    gap = (slice(100, 140), 0, idx)
    assert (lin.method[gap] == LINEAR).all() and (spl.method[gap] == SPLINE).all()
    assert (lin.method[0:10, 1, SP.body_point_index(1)] == MISSING).all()
    assert (lin.method[200] == MEASURED).all()
    e_lin = np.linalg.norm(lin.points[gap] - truth[gap], axis=-1).mean()
    e_spl = np.linalg.norm(spl.points[gap] - truth[gap], axis=-1).mean()
    assert e_spl < e_lin                 # smooth motion: the spline follows the curvature
    # linear is exactly the straight line between the bounding frames
    w = (np.arange(100, 140) - 99) / 41.0
    expect = (1 - w)[:, None, None] * truth[99, 0, idx] + w[:, None, None] * truth[140, 0, idx]
    np.testing.assert_allclose(lin.points[gap], expect, atol=1e-9)
    assert lin.counts()["linear"] == 40 * idx.size


def test_max_gap():
    pts = _smooth_points(100)
    _blank(pts, 10, 12, 0, 0)
    _blank(pts, 40, 80, 0, 0)
    res = fill_gaps(pts, "linear", max_gap=30)
    idx = SP.body_point_index(0)
    assert (res.method[10:12, 0, idx] == LINEAR).all()
    assert (res.method[40:80, 0, idx] == MISSING).all()


def test_hybrid_uses_detector_and_corrects_offset():
    rng = np.random.default_rng(5)
    truth = _smooth_points(300)
    pts = truth.copy()
    _blank(pts, 100, 160, 0, 0)
    kp = SP.keypoint_point_index
    tri = np.full_like(truth, np.nan)
    tri[:, :, kp] = truth[:, :, kp] + rng.normal(0, 2.0, truth[:, :, kp].shape) + 7.0  # biased, noisy
    tri[120:125] = np.nan                 # detector lost it for 5 frames
    res = fill_gaps(pts, "hybrid", triangulated=tri, correct_offset=True, smooth_frames=5)
    idx = SP.body_point_index(0)
    kp_body = np.intersect1d(idx, kp)
    markers = np.setdiff1d(idx, kp)
    assert (res.method[100:120, 0][:, kp_body] == HYBRID).all()
    assert (res.method[120:125, 0][:, kp_body] == LINEAR).all()       # fallback, remembered
    assert (res.method[100:160, 0][:, markers] == LINEAR).all()
    sel = np.r_[100:120, 125:160]
    err = np.linalg.norm(res.points[sel, 0][:, kp_body] - truth[sel, 0][:, kp_body], axis=-1)
    lin = fill_gaps(pts, "linear")
    err_lin = np.linalg.norm(lin.points[sel, 0][:, kp_body] - truth[sel, 0][:, kp_body], axis=-1)
    assert np.sqrt((err ** 2).mean()) < 3.0              # bias removed, noise averaged
    assert np.sqrt((err ** 2).mean()) < np.sqrt((err_lin ** 2).mean()) / 3
    raw = fill_gaps(pts, "hybrid", triangulated=tri, smooth_frames=1, correct_offset=False)
    err_raw = np.linalg.norm(raw.points[sel, 0][:, kp_body] - truth[sel, 0][:, kp_body], axis=-1)
    assert err_raw.mean() > 6.0                          # the uncorrected bias stays


def test_fill_errors():
    pts = _smooth_points(20)
    with pytest.raises(Pop3dError, match="unknown method"):
        fill_gaps(pts, "kalman")
    with pytest.raises(Pop3dError, match="hybrid needs"):
        fill_gaps(pts, "hybrid")
    with pytest.raises(Pop3dError, match=r"\(F, B, P, 3\)"):
        fill_gaps(pts[0], "linear")


def test_hybrid_rigid_fills_occluded_keypoints_and_markers():
    rng = np.random.default_rng(6)
    F = 120
    truth = np.zeros((F, 1, SP.n_points, 3))
    base = rng.normal(0, 30, (SP.n_points, 3))
    ang = np.linspace(0, 3.0, F)                             # body turns 170 deg about z
    c, s_ = np.cos(ang), np.sin(ang)
    R = np.zeros((F, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s_, s_, c, 1
    truth[:, 0] = np.einsum("fij,pj->fpi", R, base) + np.linspace(0, 300, F)[:, None, None] * [1, 0, 0]
    pts = truth.copy()
    _blank(pts, 30, 90, 0, 0)
    kp = SP.keypoint_point_index
    tri = np.full_like(truth, np.nan)
    tri[:, :, kp] = truth[:, :, kp] + rng.normal(0, 1.0, truth[:, :, kp].shape)
    occluded = SP.point_index("bp_bottomKeel")
    tri[:, :, occluded] = np.nan
    plain = fill_gaps(pts, "hybrid", triangulated=tri)
    rigid = fill_gaps(pts, "hybrid", triangulated=tri, species=SP)
    idx = SP.body_point_index(0)
    assert (plain.method[30:90, 0, occluded] == LINEAR).all()
    assert (rigid.method[30:90, 0, idx] == HYBRID).all()          # markers and occluded too
    e_r = np.linalg.norm(rigid.points[30:90, 0, idx] - truth[30:90, 0, idx], axis=-1)
    e_p = np.linalg.norm(plain.points[30:90, 0, occluded] - truth[30:90, 0, occluded], axis=-1)
    assert np.sqrt((e_r ** 2).mean()) < 2.5 and e_p.max() > 5.0


def test_paper_and_reference_gap_protocols():
    from pop3d.qa.gapfill_eval import paper_gaps, reference_gaps

    rng = np.random.default_rng(0)
    m = paper_gaps(3000, rng)
    s, a, n = gap_runs(m)
    assert abs(m.mean() - 0.25) < 0.005
    assert n.min() >= 30 and n.max() <= 90
    assert a.min() > 0 and (a + n).max() < 3000                      # never touches the ends
    assert np.all(a[1:] > (a + n)[:-1])                              # separated by >= 1 frame
    again = paper_gaps(3000, np.random.default_rng(0))
    assert np.array_equal(m, again)                                  # seeded
    r = reference_gaps(3000, np.random.default_rng(1))
    assert 0.15 < r.mean() < 0.30                                    # 30 % drawn, overlaps merge
    with pytest.raises(Pop3dError, match="too few"):
        paper_gaps(50, rng)
