"""Vectorised Gauss-Newton refinement: the least-squares optimum, point by point, to 1e-6 mm."""

import cv2
import numpy as np
import pytest
from pipeline_rig import arena_points, cv_project, rig
from scipy.optimize import least_squares

from pop3d.camera import Camera
from pop3d.lens import lens_of, project_jacobian, project_jacobian_parts
from pop3d.pipeline.triangulate import _refine, triangulate_points


@pytest.fixture(scope="module")
def cams():
    return rig()


def _optimum(cams, px, views, start):
    """Reprojection least squares of one point through cv2.projectPoints (not pop3d.lens),
    with cv2's own Jacobian (d px / d tvec, rotated into the world)."""
    def project(c, X):
        cam = cams[c]
        p, jac = cv2.projectPoints(X.reshape(1, 1, 3), cam.rvec, cam.tvec, cam.K, cam.dist)
        return p.reshape(2), jac[:, 3:6] @ cam.R

    def resid(X):
        return np.concatenate([project(c, X)[0] - px[c] for c in views])

    def jac(X):
        return np.concatenate([project(c, X)[1] for c in views])

    return least_squares(resid, start, jac=jac, method="lm", xtol=1e-15, ftol=1e-15,
                         gtol=1e-15).x


def test_refined_points_are_the_optimum(cams):
    rng = np.random.default_rng(11)
    n = 60
    X = arena_points(n, rng)
    px = np.array([cv_project(c, X) for c in cams]) + rng.normal(0, 1.5, (4, n, 2))
    px[1, :15] = np.nan                            # a quarter of the points in 3 views
    px[3, 15:25] += 45.0                           # an outlier view, rejected
    tr = triangulate_points(px, cams)
    assert not tr.used[3, 15:25].any() and tr.used[3, 25:].all()
    for i in range(n):
        views = np.flatnonzero(tr.used[:, i])
        ref = _optimum(cams, px[:, i], views, X[i])
        assert np.abs(tr.points[i] - ref).max() <= 1e-6, (i, tr.points[i] - ref)


def test_batch_refinement_equals_one_point_at_a_time(cams):
    rng = np.random.default_rng(12)
    X = arena_points(40, rng)
    px = np.array([cv_project(c, X) for c in cams]) + rng.normal(0, 2.0, (4, 40, 2))
    obs = np.ones((4, 40), bool)
    obs[0, ::3] = False
    lenses = [lens_of(c) for c in cams]
    start = X + rng.normal(0, 20.0, X.shape)        # mm off, several iterations needed
    batch = _refine(start, px, obs, lenses)
    alone = np.array([_refine(start[i:i + 1], px[:, i:i + 1], obs[:, i:i + 1], lenses)[0]
                      for i in range(40)])
    assert np.abs(batch - alone).max() < 1e-9
    assert np.abs(batch - start).max() > 5.0         # it did move


def test_jacobian_parts_equal_the_blocks():
    """Skew and the rational model k4..k6 included (what cv2 cannot check)."""
    K = np.array([[2600.0, 3.5, 1900.0], [0, 2590.0, 1070.0], [0, 0, 1]])
    dist = np.array([0.03, -0.09, -0.0017, 0.0054, 0.11, 0.01, -0.02, 0.03])
    base = rig()[2]
    cam = Camera(K, dist, base.rvec, base.tvec, (3840, 2160))
    ln = lens_of(cam)
    P = arena_points(500, np.random.default_rng(13))
    px, J, z = project_jacobian(ln, P)
    u, v, Z, ju, jv = project_jacobian_parts(ln, P[:, 0], P[:, 1], P[:, 2])
    assert np.abs(u - px[:, 0]).max() < 1e-9 and np.abs(v - px[:, 1]).max() < 1e-9
    assert np.abs(Z - z).max() < 1e-9
    assert np.abs(np.stack(ju, -1) - J[:, 0]).max() < 1e-12
    assert np.abs(np.stack(jv, -1) - J[:, 1]).max() < 1e-12
