"""Triangulation: linear DLT, refinement with distortion, robustness, bad geometry."""

import numpy as np
import pytest
from pipeline_rig import arena_points, cv_project, rig

from pop3d.lens import distort_jacobian, lens_of, project, project_jacobian, undistort
from pop3d.pipeline.triangulate import Flag, _linear, _normaliser, dlt, triangulate, triangulate_points


@pytest.fixture(scope="module")
def cams():
    return rig()


@pytest.fixture(scope="module")
def scene(cams):
    rng = np.random.default_rng(1)
    X = arena_points(2000, rng)
    px = np.array([cv_project(c, X) for c in cams])
    return X, px


def test_projection_matches_opencv(cams, scene):
    X, px = scene
    for c, cam in enumerate(cams):
        assert np.abs(project(lens_of(cam), X)[0] - px[c]).max() < 1e-6


def test_projection_keeps_skew():
    cam = rig(skew=3.0)[0]
    X = arena_points(50, np.random.default_rng(2))
    base = cv_project(rig()[0], X)  # opencv ignores skew: add it by hand on the distorted coords
    lens = lens_of(cam)
    yd = (base[:, 1] - lens.cy) / lens.fy
    assert np.allclose(project(lens, X)[0][:, 0], base[:, 0] + 3.0 * yd, atol=1e-6)


def test_undistort_inverts_distortion(cams, scene):
    X, px = scene
    lens = lens_of(cams[0])
    xy = undistort(lens, px[0])
    Xc = X @ lens.R.T + lens.t
    assert np.abs(xy - Xc[:, :2] / Xc[:, 2:]).max() < 1e-12


def test_jacobians_match_finite_differences(cams, scene):
    X, _ = scene
    lens = lens_of(cams[1])
    _, J, _ = project_jacobian(lens, X[:20])
    h = 1e-4
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        fd = (project(lens, X[:20] + d)[0] - project(lens, X[:20] - d)[0]) / (2 * h)
        assert np.allclose(J[:, :, k], fd, rtol=1e-6, atol=1e-6)
    x, y = np.array([0.3, -0.2]), np.array([0.1, 0.25])
    _, _, Jd = distort_jacobian(lens, x, y)
    xd1, yd1, _ = distort_jacobian(lens, x + 1e-7, y)
    xd0, yd0, _ = distort_jacobian(lens, x - 1e-7, y)
    assert np.allclose(Jd[:, 0, 0], (xd1 - xd0) / 2e-7, atol=1e-6)
    assert np.allclose(Jd[:, 1, 0], (yd1 - yd0) / 2e-7, atol=1e-6)


def test_exact_points_recovered(cams, scene):
    X, px = scene
    assert np.abs(triangulate(px, cams) - X).max() < 1e-6


def test_linear_dlt_equals_svd_dlt(cams, scene):
    X, px = scene
    rng = np.random.default_rng(3)
    pxn = px + rng.normal(0, 2.0, px.shape)
    lenses = [lens_of(c) for c in cams]
    nx = np.array([undistort(ln, pxn[i]) for i, ln in enumerate(lenses)])
    c, s = _normaliser(lenses)
    Ps = np.array([np.hstack([ln.R, ((ln.R @ c + ln.t) / s)[:, None]]) for ln in lenses])
    obs = np.ones(nx.shape[:2], bool)
    obs[0, :500] = False  # some points in 3 views only
    h = dlt(nx, obs, Ps)
    rows = []
    for ci in range(4):
        w = obs[ci][:, None]
        rows += [(nx[ci, :, 0:1] * Ps[ci, 2] - Ps[ci, 0]) * w, (nx[ci, :, 1:2] * Ps[ci, 2] - Ps[ci, 1]) * w]
    hs = np.linalg.svd(np.stack(rows, 1))[2][:, -1]
    Xa = c + s * h[:, :3] / h[:, 3:]
    Xb = c + s * hs[:, :3] / hs[:, 3:]
    assert np.abs(Xa - Xb).max() < 1e-6
    assert np.abs(_linear(nx, obs, lenses, c, s) - Xa).max() < 1e-9


def test_refinement_beats_linear_with_noise(cams, scene):
    X, px = scene
    rng = np.random.default_rng(4)
    pxn = px + rng.normal(0, 2.0, px.shape)
    lin = triangulate_points(pxn, cams, refine=False, robust=False).points
    ref = triangulate_points(pxn, cams).points
    e_lin = np.sqrt(((lin - X) ** 2).sum(1).mean())
    e_ref = np.sqrt(((ref - X) ** 2).sum(1).mean())
    assert e_ref <= e_lin * 1.001
    assert e_ref < 5.0  # mm, sigma 2 px at 4K, ~3.5 m


def test_one_bad_view_is_rejected(cams, scene):
    X, px = scene
    rng = np.random.default_rng(5)
    pxn = px + rng.normal(0, 1.0, px.shape)
    bad = pxn.copy()
    n = 200
    bad[2, :n] += rng.choice([-1, 1], (n, 2)) * rng.uniform(40, 120, (n, 2))
    tr = triangulate_points(bad[:, :n], cams)
    assert (tr.flags & Flag.VIEW_REJECTED).all()
    assert not tr.used[2].any() and tr.used[[0, 1, 3]].all()
    err = np.linalg.norm(tr.points - X[:n], axis=1)
    naive = np.linalg.norm(triangulate_points(bad[:, :n], cams, robust=False).points - X[:n], axis=1)
    assert np.median(err) < 3.0 and np.median(naive) > 2 * np.median(err)
    assert np.nanmax(tr.residuals[2]) > 10  # the residual of the rejected view is reported


def test_missing_views_and_single_view(cams, scene):
    X, px = scene
    p = px[:, :4].copy()
    p[:2, 0] = np.nan  # 2 views left
    p[1:, 1] = np.nan  # 1 view only
    p[:, 2] = np.nan  # none
    tr = triangulate_points(p, cams)
    assert np.abs(tr.points[0] - X[0]).max() < 1e-6 and tr.n_views[0] == 2
    assert np.isnan(tr.points[1:3]).all()
    assert tr.flags[1] & Flag.TOO_FEW_VIEWS and tr.flags[2] & Flag.TOO_FEW_VIEWS
    assert "too few views" in tr.problems()[0]
    assert np.isnan(tr.residuals[:, 1]).all()  # no point, no residual
    assert np.isfinite(tr.residuals[2:, 0]).all() and np.isnan(tr.residuals[:2, 0]).all()


def test_near_parallel_rays_give_nan():
    base = rig()[0]
    other = base.with_pose(base.rvec, base.tvec + np.array([2.0, 0, 0]))  # 2 mm baseline
    X = np.array([[0.0, 700.0, 150.0]])
    px = np.array([cv_project(base, X), cv_project(other, X)])
    tr = triangulate_points(px, [base, other])
    assert np.isnan(tr.points).all()
    assert tr.flags[0] & Flag.NEAR_PARALLEL
    assert tr.max_angle_deg[0] < 0.1


def test_shape_errors(cams):
    with pytest.raises(ValueError, match=r"\(C=4, N, 2\)"):
        triangulate(np.zeros((3, 5, 2)), cams)
