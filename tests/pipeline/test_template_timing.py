"""The time offset in the template solve (issue 12): its share of the covariance and the search cost.

A wrong video -> mo-cap offset moves every pose along its motion; the templates absorb
the shift. The offset is one more unknown shared by every keypoint: its linearised
variance must equal the curvature of the chi-square profile (p re-solved at each
offset), each point's covariance grows by var * g g' with g its shift per frame of
offset, and the cost the search compares must not fall when a frame loses its pose.
"""

import numpy as np
import pytest
from pipeline_rig import cv_project, rig

from pop3d.geometry import rodrigues_to_matrix
from pop3d.pipeline.template import body_noise, click_noise_px, click_triangulation, solve_templates
from pop3d.pipeline.template_timing import OffsetShare, long_axis_cause, offset_terms, profile_sd

KB = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0])  # head x4, backpack x5


@pytest.fixture(scope="module")
def cams():
    return rig()


def moving_session(cams, seed, sigma=1.0, Fa=5, B=2):
    """Markers, keypoints, a pose per frame and its rate (rad and mm per mo-cap frame), clicks at offset 0."""
    rng = np.random.default_rng(seed)
    K = len(KB)
    mk = rng.normal(0, 15, (B, 2, 4, 3))
    kp = np.where(KB[None, :, None] == 1, rng.normal(0, 25, (B, K, 3)), rng.normal(0, 70, (B, K, 3)))
    rot = rng.normal(0, 1.0, (Fa, B, 2, 3))
    omega = rng.normal(0, 0.03, (Fa, B, 2, 3))  # rad per mo-cap frame
    t0 = np.stack([rng.uniform(-500, 500, (Fa, B, 2)), rng.uniform(200, 1200, (Fa, B, 2)),
                   rng.uniform(100, 250, (Fa, B, 2))], -1)
    vel = rng.normal(0, 4.0, (Fa, B, 2, 3))  # mm per mo-cap frame

    def poses(d):
        return rodrigues_to_matrix(rot + d * omega), t0 + d * vel

    R, t = poses(0.0)
    X = np.einsum("fbkij,bkj->fbki", R[:, :, KB], kp) + t[:, :, KB]
    clicks = np.full((len(cams), Fa, B, K, 2), np.nan)
    for c, cam in enumerate(cams):
        p = cv_project(cam, X.reshape(-1, 3)).reshape(Fa, B, K, 2)
        W, H = cam.size
        inside = (p[..., 0] >= 0) & (p[..., 0] <= W) & (p[..., 1] >= 0) & (p[..., 1] <= H)
        clicks[c] = np.where(inside[..., None], p + rng.normal(0, sigma, p.shape), np.nan)
    res, nu = np.full((10, B, 2), 0.3), np.full((10, B, 2), 4)
    return clicks, poses, body_noise(mk, res, nu)


class _Poses:
    def __init__(self, R, t):
        self.R, self.t = R, t


def test_linearised_offset_variance_is_the_profile_curvature(cams):
    clicks, poses, noise = moving_session(cams, 5)
    at = lambda d: _Poses(*poses(d))  # noqa: E731 - the pose series at offset d
    sol = solve_templates(clicks, *poses(0.0), KB, cams, noise, sigma_click_px=1.0,
                          **offset_terms(at, 0.0, {}))
    base = solve_templates(clicks, *poses(0.0), KB, cams, noise, sigma_click_px=1.0)
    grid = np.linspace(-0.6, 0.6, 7)
    cost = [solve_templates(clicks, *poses(d), KB, cams, noise, sigma_click_px=1.0, reject=False,
                            tail=False).cost for d in grid]
    curvature = np.polyfit(grid, cost, 2)[0]  # cost ~ c0 + curvature (d - d0)^2, information = curvature
    assert sol.offset_sd_frames == pytest.approx(1 / np.sqrt(curvature), rel=0.15)
    # each point's covariance grows by var(delta) g g': rank one, g = the point's shift per frame of offset
    ok = base.placed & sol.placed
    extra = sol.cov[ok] - base.cov[ok]
    ev = np.linalg.eigvalsh(extra)
    assert (ev[:, :2] > -1e-6 * ev[:, 2:]).all() and (ev[:, 2] > 0).all()
    h = 0.05
    shift = (solve_templates(clicks, *poses(h), KB, cams, noise, sigma_click_px=1.0, reject=False).points
             - solve_templates(clicks, *poses(-h), KB, cams, noise, sigma_click_px=1.0, reject=False).points) / (2 * h)
    g2 = np.einsum("ni,ni->n", shift[ok], shift[ok])
    assert ev[:, 2] == pytest.approx(sol.offset_sd_frames**2 * g2, rel=0.1)


def test_flat_profile_widens_the_offset_and_refuses_what_it_moves(cams):
    clicks, poses, noise = moving_session(cams, 6)
    at = lambda d: _Poses(*poses(d))  # noqa: E731
    flat = {"grid": list(np.arange(-6, 6.01, 0.5)), "chi2": [100.0] * 25}
    sharp = solve_templates(clicks, *poses(0.0), KB, cams, noise, sigma_click_px=1.0, **offset_terms(at, 0.0, {}))
    wide = solve_templates(clicks, *poses(0.0), KB, cams, noise, sigma_click_px=1.0, **offset_terms(at, 0.0, flat))
    assert wide.offset_sd_frames == pytest.approx(profile_sd(flat["grid"], flat["chi2"], 0.0))
    assert wide.offset_sd_frames > 5 * sharp.offset_sd_frames
    assert wide.placed.sum() < sharp.placed.sum()
    assert (wide.uncertainty_mm[sharp.placed] >= sharp.uncertainty_mm[sharp.placed] - 1e-9).all()
    assert offset_terms(at, 0.0, None) == {}  # the search's own solves carry no share


def test_profile_sd_closed_forms():
    g = np.arange(-6, 6.001, 0.05)
    s = 0.4
    chi2 = 300 + (g - 1.0) ** 2 / s**2
    assert profile_sd(g, chi2, 1.0) == pytest.approx(s, rel=0.01)
    assert profile_sd(g, chi2, 1.5) == pytest.approx(np.hypot(s, 0.5), rel=0.01)  # bias counts
    two = 300 + np.minimum((g + 1) ** 2, (g - 2.75) ** 2 + 0.4 * s**2) / s**2  # two minima, 3.75 frames apart
    assert profile_sd(g, two, -1.0) > 2.0
    flat = np.full_like(g, 350.0)
    assert profile_sd(g, flat, 0.0) == pytest.approx(np.sqrt(np.mean(g**2)), rel=1e-9)
    assert np.isnan(profile_sd([0.0, 0.5], [1.0, 2.0], 0.0))
    assert np.isfinite(profile_sd(g, np.where(g > 3, np.nan, chi2), 1.0))


def test_a_frame_without_pose_costs_its_expectation(cams):
    clicks, poses, noise = moving_session(cams, 7, sigma=0.0)
    R, t = poses(0.0)
    full = solve_templates(clicks, R, t, KB, cams, noise, sigma_click_px=0.5, reject=False, tail=False)
    assert full.cost < 1e-6  # exact clicks
    R2, t2 = R.copy(), t.copy()
    R2[2, 0, 1], t2[2, 0, 1] = np.nan, np.nan  # frame 2 loses bird 0's head pose
    lost = solve_templates(clicks, R2, t2, KB, cams, noise, sigma_click_px=0.5, reject=False, tail=False)
    n = int(np.isfinite(clicks[:, 2, 0, KB == 1, 0]).sum())
    assert n > 0 and lost.cost == pytest.approx(2.0 * n, abs=1e-5)


def test_refusal_message_names_the_time_offset_when_it_makes_the_long_axis():
    gain = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 0.1]])
    share = OffsetShare(1.5, gain)
    assert share.cov_add[0, 2, 2] == pytest.approx(1.5**2 * 9.0)
    assert "time offset" in long_axis_cause(share, 0, 4.8)[0]
    assert "small angle" in long_axis_cause(share, 1, 4.8)[0]
    assert long_axis_cause(None, 0, 4.8) == ("rays at a small angle", "click it in a view at a wider angle")


def test_the_search_can_share_one_click_triangulation(cams):
    # the triangulation depends on the clicks only: computed once, it gives the solves their own result
    clicks, poses, noise = moving_session(cams, 9)
    tri = click_triangulation(clicks, cams)
    assert click_noise_px(tri[0]) == solve_templates(clicks, *poses(0.0), KB, cams, noise).sigma_click_px
    for d in (-1.5, 0.0, 2.0):
        own = solve_templates(clicks, *poses(d), KB, cams, noise, sigma_click_px=1.0, reject=False, tail=False)
        shared = solve_templates(clicks, *poses(d), KB, cams, noise, sigma_click_px=1.0, reject=False, tail=False,
                                 triangulation=tri)
        assert shared.cost == own.cost
        np.testing.assert_array_equal(shared.points, own.points)
    assert click_noise_px(np.nan) == 1.0 and click_noise_px(0.0) == 1.0 and click_noise_px(0.7) == 0.7


def test_each_point_stops_at_its_tolerance_and_the_search_cost_is_converged(cams):
    clicks, poses, noise = moving_session(cams, 12)
    tight = solve_templates(clicks, *poses(0.7), KB, cams, noise, sigma_click_px=1.0, tolerance_mm=1e-11)
    usual = solve_templates(clicks, *poses(0.7), KB, cams, noise, sigma_click_px=1.0)
    np.testing.assert_allclose(usual.points, tight.points, rtol=0, atol=1e-6)
    np.testing.assert_allclose(usual.cov, tight.cov, rtol=1e-6, atol=0)
    for d in (-2.0, 0.0, 0.7):
        kw = {"sigma_click_px": 1.0, "reject": False, "tail": False}
        exact = solve_templates(clicks, *poses(d), KB, cams, noise, tolerance_mm=1e-11, **kw).cost
        search = solve_templates(clicks, *poses(d), KB, cams, noise, tolerance_mm=1e-5, **kw).cost
        assert 0.0 <= search - exact < 1e-6 * max(exact, 1.0)
