"""Multi-view triangulation: linear DLT on undistorted points, then refinement.

1. Every observed pixel is undistorted to normalised coordinates (Newton, to
   convergence) and a homogeneous DLT is solved from all views that see the
   point (Hartley & Zisserman, 2nd ed., sec. 12.2). World coordinates are
   centred on the cameras and scaled by their spread first, so the 4x4 normal
   matrix keeps double precision; its smallest eigenvector is found by inverse
   iteration started from the inhomogeneous solution, which equals the SVD
   solution of the same system to ~1e-9 mm.
2. Gauss-Newton (Levenberg-Marquardt damped) minimises the reprojection error
   in pixels with the full distortion model, vectorised over points.
3. Points seen in >= 3 views whose worst view is off by more than ``outlier_px``
   are re-solved from every pair and every leave-one-out subset; the subset with
   the most views within ``outlier_px`` (then the lowest error) wins and the
   other views are rejected (flagged, never silently).
"""

from __future__ import annotations

import enum
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..lens import lens_of, project_jacobian_parts, project_xy, undistort

if TYPE_CHECKING:
    from ..camera import Camera

__all__ = ["Flag", "Triangulation", "dlt", "triangulate", "triangulate_points"]


class Flag(enum.IntFlag):
    """Why a triangulated point is missing or suspicious (bit mask per point)."""

    OK = 0
    TOO_FEW_VIEWS = 1  #: fewer than 2 views observe it -> NaN
    NEAR_PARALLEL = 2  #: rays meet at less than ``min_angle_deg`` -> NaN
    BEHIND_CAMERA = 4  #: solution behind a camera that observed it -> NaN
    VIEW_REJECTED = 8  #: one or more views dropped as outliers (see ``used``)
    HIGH_RESIDUAL = 16  #: some used view still off by more than ``outlier_px``

    @classmethod
    def describe(cls, value: int) -> str:
        """Readable list of the flags set in ``value``."""
        names = [(f.name or "").lower().replace("_", " ") for f in cls if f and value & f]
        return ", ".join(names) if names else "ok"


@dataclass(frozen=True)
class Triangulation:
    """Result of :func:`triangulate_points`.

    Attributes
    ----------
    points : (N, 3) float64, world mm; NaN where flagged TOO_FEW_VIEWS, NEAR_PARALLEL or BEHIND_CAMERA
    residuals : (C, N) float64, reprojection error per view, px; NaN where the view has no observation
    used : (C, N) bool, views used in the final solution
    n_views : (N,) int64, views used
    flags : (N,) int64, :class:`Flag` bit mask
    max_angle_deg : (N,) float64, largest angle between two used rays, degrees
    """

    points: np.ndarray
    residuals: np.ndarray
    used: np.ndarray
    n_views: np.ndarray
    flags: np.ndarray
    max_angle_deg: np.ndarray

    def problems(self, names=None) -> list[str]:
        """One message per flagged point, e.g. ``"point 3: near parallel"``."""
        out = []
        for i in np.flatnonzero(self.flags):
            label = names[i] if names is not None else f"point {i}"
            out.append(f"{label}: {Flag.describe(int(self.flags[i]))}")
        return out


def _normaliser(lenses):
    """World similarity (centre c, scale s) that makes the cameras' spread ~1."""
    centres = np.array([ln.center for ln in lenses])
    c = centres.mean(0)
    s = float(np.sqrt(((centres - c) ** 2).sum(1).mean())) or 1.0
    return c, s


def dlt(norm_xy, obs, Ps):
    """Homogeneous DLT from normalised undistorted coordinates, all views at once.

    Parameters
    ----------
    norm_xy : (C, N, 2) float64, undistorted normalised coordinates
    obs : (C, N) bool, view observes the point
    Ps : (C, 3, 4) float64, normalised projection matrices (of scaled world coordinates)

    Returns
    -------
    (N, 4) float64, homogeneous solution (unit norm), in scaled world coordinates
    """
    C, N = obs.shape
    # sum_c r0 r0^T + r1 r1^T with r0 = u P3 - P1, r1 = v P3 - P2, expanded so that
    # M = features (N, 4C) @ constants (4C, 16): one BLAS product for all points.
    P1, P2, P3 = Ps[:, 0], Ps[:, 1], Ps[:, 2]  # (C, 4)
    def outer(a, b):
        return np.einsum("ci,cj->cij", a, b)

    consts = np.stack([outer(P3, P3), -(outer(P3, P1) + outer(P1, P3)),
                       -(outer(P3, P2) + outer(P2, P3)), outer(P1, P1) + outer(P2, P2)], axis=1)
    w = obs.astype(np.float64)
    u = np.where(obs, norm_xy[..., 0], 0.0)
    v_ = np.where(obs, norm_xy[..., 1], 0.0)
    feats = np.stack([u * u + v_ * v_, u, v_, w], axis=1).reshape(4 * C, N)  # (4C, N)
    M = (consts.reshape(4 * C, 16).T @ feats).reshape(4, 4, N)  # entries along the last axis
    # smallest eigenvector by inverse iteration with the adjugate (= det * inverse),
    # started from e4 (X4 dominates in the scaled coordinates); each step shrinks
    # the error by lambda_1 / lambda_2 (~1e-4 for pixel-level noise).
    adj = _adjugate4(M)
    v = adj[:, 3].copy()  # (4, N)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(4):
            v /= np.sqrt((v * v).sum(0))
            v = (adj * v[None]).sum(1)
        v = (v / np.sqrt((v * v).sum(0))).T
    return v


def _adjugate4(a):
    """(4, 4, N) adjugates (det * inverse) by 2x2 sub-determinants (Laplace expansion)."""
    a = [[a[i, j] for j in range(4)] for i in range(4)]
    s0 = a[0][0] * a[1][1] - a[1][0] * a[0][1]
    s1 = a[0][0] * a[1][2] - a[1][0] * a[0][2]
    s2 = a[0][0] * a[1][3] - a[1][0] * a[0][3]
    s3 = a[0][1] * a[1][2] - a[1][1] * a[0][2]
    s4 = a[0][1] * a[1][3] - a[1][1] * a[0][3]
    s5 = a[0][2] * a[1][3] - a[1][2] * a[0][3]
    c5 = a[2][2] * a[3][3] - a[3][2] * a[2][3]
    c4 = a[2][1] * a[3][3] - a[3][1] * a[2][3]
    c3 = a[2][1] * a[3][2] - a[3][1] * a[2][2]
    c2 = a[2][0] * a[3][3] - a[3][0] * a[2][3]
    c1 = a[2][0] * a[3][2] - a[3][0] * a[2][2]
    c0 = a[2][0] * a[3][1] - a[3][0] * a[2][1]
    b = [
        [a[1][1] * c5 - a[1][2] * c4 + a[1][3] * c3, -a[0][1] * c5 + a[0][2] * c4 - a[0][3] * c3,
         a[3][1] * s5 - a[3][2] * s4 + a[3][3] * s3, -a[2][1] * s5 + a[2][2] * s4 - a[2][3] * s3],
        [-a[1][0] * c5 + a[1][2] * c2 - a[1][3] * c1, a[0][0] * c5 - a[0][2] * c2 + a[0][3] * c1,
         -a[3][0] * s5 + a[3][2] * s2 - a[3][3] * s1, a[2][0] * s5 - a[2][2] * s2 + a[2][3] * s1],
        [a[1][0] * c4 - a[1][1] * c2 + a[1][3] * c0, -a[0][0] * c4 + a[0][1] * c2 - a[0][3] * c0,
         a[3][0] * s4 - a[3][1] * s2 + a[3][3] * s0, -a[2][0] * s4 + a[2][1] * s2 - a[2][3] * s0],
        [-a[1][0] * c3 + a[1][1] * c1 - a[1][2] * c0, a[0][0] * c3 - a[0][1] * c1 + a[0][2] * c0,
         -a[3][0] * s3 + a[3][1] * s1 - a[3][2] * s0, a[2][0] * s3 - a[2][1] * s1 + a[2][2] * s0],
    ]
    return np.array(b)


def _linear(norm_xy, obs, lenses, c, s):
    Ps = np.array([np.hstack([ln.R, ((ln.R @ c + ln.t) / s)[:, None]]) for ln in lenses])
    h = dlt(norm_xy, obs, Ps)
    with np.errstate(divide="ignore", invalid="ignore"):
        return c + s * h[:, :3] / h[:, 3:4]


def _refine(X, px, obs, lenses, iterations=10, tol_mm=1e-7):
    """Gauss-Newton/LM on the pixel reprojection error of the observed views.

    All points at once: the 3x3 normal equations are accumulated entry by entry
    (six unique entries of J^T J, three of J^T r) and solved in closed form, so
    every operation is element-wise over points. Each iteration projects once:
    the Jacobian at the candidate serves the next step when the candidate is
    accepted. Points whose step falls below ``tol_mm`` leave the active set.

    Parameters
    ----------
    X : (N, 3) float64, world mm, finite start
    px : (C, N, 2) float64, pixels; obs : (C, N) bool
    lenses : C :class:`pop3d.lens.Lens`

    Returns
    -------
    (N, 3) float64, world mm
    """
    X = np.array(X, dtype=np.float64)
    w = obs.astype(np.float64)
    pu = np.where(obs, px[..., 0], 0.0)
    pv = np.where(obs, px[..., 1], 0.0)
    act = np.arange(len(X))
    lam = np.full(len(X), 1e-6)
    cur, Hg = _normal_equations(X.T, pu, pv, w, lenses)
    for _ in range(iterations):
        if len(act) == 0:
            break
        dX = _solve3(Hg, lam)
        new, Hg_new = _normal_equations(X[act].T + dX, pu[:, act], pv[:, act], w[:, act], lenses)
        better = new <= cur
        X[act[better]] += dX.T[better]
        cur = np.where(better, new, cur)
        Hg = np.where(better, Hg_new, Hg)
        lam = np.where(better, lam * 0.3, lam * 10.0)
        moving = np.abs(dX).max(0) >= tol_mm
        act, cur, lam, Hg = act[moving], cur[moving], lam[moving], Hg[:, moving]
    return X


def _normal_equations(Xt, pu, pv, w, lenses):
    """Cost (N,) px^2 and (9, N): J^T J entries 00, 01, 02, 11, 12, 22, then J^T r."""
    cost = 0.0
    Hg = np.zeros((9, Xt.shape[1]))
    for ci, ln in enumerate(lenses):
        u, v, _, ju, jv = project_jacobian_parts(ln, Xt[0], Xt[1], Xt[2])
        m = w[ci]
        ru, rv = np.where(m > 0, u - pu[ci], 0.0), np.where(m > 0, v - pv[ci], 0.0)
        ju = [j * m for j in ju]
        jv = [j * m for j in jv]
        cost = cost + (ru * ru + rv * rv)
        for k, (a, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            Hg[k] += ju[a] * ju[b] + jv[a] * jv[b]
        for a in range(3):
            Hg[6 + a] += ju[a] * ru + jv[a] * rv
    return cost, Hg


def _solve3(Hg, lam):
    """(3, N) damped Gauss-Newton steps -(H + lam diag(H) + 1e-12 I)^-1 g, closed form.

    Non-finite systems give a zero step (the point stays where it is).
    """
    a00, a01, a02, a11, a12, a22, g0, g1, g2 = Hg
    d0 = a00 * (1.0 + lam) + 1e-12
    d1 = a11 * (1.0 + lam) + 1e-12
    d2 = a22 * (1.0 + lam) + 1e-12
    c00 = d1 * d2 - a12 * a12
    c01 = a02 * a12 - a01 * d2
    c02 = a01 * a12 - a02 * d1
    c11 = d0 * d2 - a02 * a02
    c12 = a01 * a02 - d0 * a12
    c22 = d0 * d1 - a01 * a01
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        det = d0 * c00 + a01 * c01 + a02 * c02
        dX = -np.array([c00 * g0 + c01 * g1 + c02 * g2, c01 * g0 + c11 * g1 + c12 * g2,
                        c02 * g0 + c12 * g1 + c22 * g2]) / det
    dX[:, ~np.isfinite(dX).all(0)] = 0.0
    return dX


def _residuals(X, px, obs, lenses):
    """Reprojection error (C, N) px (NaN where not observed) and depth (C, N) mm."""
    C, N = obs.shape
    res, depth = np.empty((C, N)), np.empty((C, N))
    for ci, ln in enumerate(lenses):
        u, v, depth[ci] = project_xy(ln, X)
        r = np.hypot(u - px[ci, :, 0], v - px[ci, :, 1])
        res[ci] = np.where(obs[ci], r, np.nan)
    return res, depth


def _solve(norm_xy, px, obs, lenses, c, s, refine):
    X = _linear(norm_xy, obs, lenses, c, s)
    if refine:
        good = np.isfinite(X).all(1)
        X[good] = _refine(X[good], px[:, good], obs[:, good], lenses)
    return X


def _robust(X, norm_xy, px, obs, lenses, c, s, refine, outlier_px):
    """Re-solve points whose worst view exceeds ``outlier_px`` from view subsets."""
    C = len(lenses)
    res = _residuals(X, px, obs, lenses)[0]
    n_obs = obs.sum(0)
    todo = np.flatnonzero((n_obs >= 3) & (np.nanmax(np.where(obs, res, 0.0), axis=0) > outlier_px))
    used = obs.copy()
    if len(todo) == 0:
        return X, used
    subsets = [set(p) for p in itertools.combinations(range(C), 2)]
    subsets += [set(range(C)) - {k} for k in range(C)] if C > 3 else []
    best_used = _best_subsets(subsets, norm_xy[:, todo], px[:, todo], obs[:, todo], lenses,
                              (c, s), refine, outlier_px)
    # final solve on each winner's inliers (when it has >= 2), else keep all views
    enough = best_used.sum(0) >= 2
    final_obs = np.where(enough[None], best_used, obs[:, todo])
    Xf = _solve(norm_xy[:, todo], px[:, todo], final_obs, lenses, c, s, refine)
    X = X.copy()
    X[todo] = Xf
    used[:, todo] = final_obs
    return X, used


def _best_subsets(subsets, norm_xy, px, obs, lenses, norm, refine, outlier_px):
    """(C, T) inliers of the best view subset of each of T points.

    Every subset's problem is laid side by side ((C, S*T) arrays) and solved once;
    the subset with the most views within ``outlier_px`` wins, then the lowest mean
    inlier error (the first such subset on ties).
    """
    C, T = obs.shape
    S = len(subsets)
    member = np.array([[ci in sub for sub in subsets] for ci in range(C)])      # (C, S)
    o_all = (member[:, :, None] & obs[:, None, :]).reshape(C, S * T)

    def tile(a):
        return np.broadcast_to(a[:, None], (C, S) + a.shape[1:]).reshape((C, S * T) + a.shape[2:])

    Xs = _solve(tile(norm_xy), tile(px), o_all, lenses, *norm, refine)
    r_all = _residuals(Xs, tile(px), tile(obs), lenses)[0].reshape(C, S, T)
    valid_all = o_all.reshape(C, S, T).sum(0) >= 2                               # (S, T)
    best_key = np.full((T, 2), [-1.0, np.inf])
    best_used = obs.copy()
    for k in range(S):
        r, valid = r_all[:, k], valid_all[k]
        inl = obs & (r <= outlier_px)
        cnt = inl.sum(0)
        n_in = cnt.astype(float)
        err = np.where(cnt > 0, np.where(inl, r, 0.0).sum(0) / np.maximum(cnt, 1), np.inf)
        better = valid & ((n_in > best_key[:, 0]) | ((n_in == best_key[:, 0]) & (err < best_key[:, 1])))
        best_key[better] = np.stack([n_in, err], 1)[better]
        best_used[:, better] = inl[:, better]
    return best_used


def _max_ray_angle(X, used, lenses):
    """(N,) largest angle (degrees) between the rays of two used views."""
    d = np.array([X - ln.center for ln in lenses])  # (C, N, 3)
    d /= np.sqrt(np.einsum("cni,cni->cn", d, d))[..., None]
    low = np.ones(len(X))                           # smallest cosine = largest angle
    for a, b in itertools.combinations(range(len(lenses)), 2):
        cosang = np.einsum("ni,ni->n", d[a], d[b])
        low = np.where(used[a] & used[b], np.fmin(low, cosang), low)
    return np.degrees(np.arccos(np.clip(low, -1.0, 1.0)))


def triangulate_points(points_2d, cameras, *, refine: bool = True, robust: bool = True,
                       outlier_px: float = 10.0, min_angle_deg: float = 2.0) -> Triangulation:
    """Triangulate N points from C views, with per-view residuals and flags.

    Parameters
    ----------
    points_2d : (C, N, 2) float64
        Pixels (OpenCV convention, with distortion); NaN where the camera has no observation.
    cameras : sequence of C :class:`pop3d.camera.Camera`
    refine : bool
        Minimise the reprojection error (with distortion) after the linear DLT.
    robust : bool
        For points in >= 3 views, reject views off by more than ``outlier_px``.
    outlier_px : float
        Reprojection error (px) above which a view counts as an outlier.
    min_angle_deg : float
        Points whose used rays all meet at less than this angle are NaN (NEAR_PARALLEL).

    Returns
    -------
    Triangulation
    """
    px = np.asarray(points_2d, dtype=np.float64)
    if px.ndim != 3 or px.shape[-1] != 2 or px.shape[0] != len(cameras):
        raise ValueError(f"points_2d must be (C={len(cameras)}, N, 2), got {px.shape}")
    lenses = [lens_of(cam) for cam in cameras]
    C, N = px.shape[:2]
    obs = np.isfinite(px).all(-1)
    norm_xy = np.array([undistort(ln, px[ci]) for ci, ln in enumerate(lenses)]).reshape(C, N, 2)
    c, s = _normaliser(lenses)
    flags = np.zeros(N, np.int64)
    few = obs.sum(0) < 2
    flags[few] |= Flag.TOO_FEW_VIEWS
    obs_ok = obs & ~few[None]
    X = _solve(norm_xy, px, obs_ok, lenses, c, s, refine)
    used = obs_ok.copy()
    if robust and C >= 3:
        X, used = _robust(X, norm_xy, px, obs_ok, lenses, c, s, refine, outlier_px)
    rejected = (obs_ok & ~used).any(0)
    flags[rejected] |= Flag.VIEW_REJECTED
    res, depth = _residuals(X, px, obs, lenses)
    behind = (used & ~(depth > 0)).any(0) & ~few
    flags[behind] |= Flag.BEHIND_CAMERA
    ang = _max_ray_angle(X, used, lenses)
    parallel = ~few & ~behind & (ang < min_angle_deg)
    flags[parallel] |= Flag.NEAR_PARALLEL
    high = (used & (res > outlier_px)).any(0) & ~few
    flags[high] |= Flag.HIGH_RESIDUAL
    X[few | behind | parallel] = np.nan
    return Triangulation(points=X, residuals=res, used=used, n_views=used.sum(0).astype(np.int64),
                         flags=flags, max_angle_deg=ang)


def triangulate(points_2d: ArrayLike, cameras: Sequence[Camera]) -> np.ndarray:
    """Triangulate N points seen in up to C cameras.

    Parameters
    ----------
    points_2d : (C, N, 2) float64
        Pixels (OpenCV convention, distorted as recorded); NaN where a camera has no observation.
    cameras : sequence of C :class:`pop3d.camera.Camera`

    Returns
    -------
    (N, 3) float64
        World mm. NaN where fewer than 2 views see the point, the rays are nearly
        parallel, or the solution lies behind a camera (see :func:`triangulate_points`
        for the reasons, per-view residuals and rejected views).
    """
    return triangulate_points(points_2d, cameras).points
