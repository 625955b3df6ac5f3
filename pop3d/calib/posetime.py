"""One camera's pose, time offset and clock drift on the mo-cap markers it sees, and how well they are known.

The world is held by the mo-cap and every camera has its own clock (the mo-cap's
is the reference), so nothing is shared between cameras: the bundle adjustment of
all cameras (:func:`pop3d.calib.extrinsics.refine_poses_and_offsets`) is one small
problem per camera (6 pose parameters, the offset, the drift), solved here with a
dense Jacobian (exact trust-region steps, no iterative solver).

How well the offset and the drift are known comes from the Jacobian and the
inliers' scatter, which assumes independent errors. A marker finder's errors are
not independent (a ball's centroid moves in steps with the ball, its lit top
biases it), so the residuals are also read as a time offset per stretch of the
recording (:data:`BLOCK_S`): their scatter about the fit against what the
Jacobian predicts for them (``inflation``, a reduced chi-square, at least 1)
scales the 1-sigmas (``lag_sd_ms``, ``drift_sd_ppm``). The centre's 1-sigma is at
least the cluster-robust (sandwich) one with a cluster per marker
(:func:`centre_sd_clustered`): on a 1280x720 session the Jacobian's alone was 2-4
times below the centres' errors, the cluster-robust one 0.6-2.3 times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PoseTimeFit", "fit_pose_time", "centre_sd_clustered", "BLOCK_S"]

#: length of the stretches whose time offsets check the stated 1-sigma, s
BLOCK_S = 1.0


@dataclass
class PoseTimeFit:
    """One camera's refined pose and clock (``drift_ppm`` NaN when not fitted).

    ``lag_ms``: time offset (+ = mo-cap later) at ``ref_frame``, the camera's mean observed mo-cap frame;
    ``errors_px`` (N,) reprojection errors; ``lag_sd_ms``, ``drift_sd_ppm``, ``centre_sd_mm``: 1-sigmas
    from the Jacobian and the inliers' scatter, the first two times ``sqrt(inflation)``, the centre's at
    least its cluster-robust one (:func:`centre_sd_clustered`, a cluster per marker);
    ``inflation``: the stretches' time offsets' reduced chi-square (at least 1; 1 when fewer than 4
    stretches); ``n_blocks``: those stretches.
    """

    camera: object
    lag_ms: float
    drift_ppm: float
    errors_px: np.ndarray
    ref_frame: float
    lag_sd_ms: float = np.inf
    drift_sd_ppm: float = np.inf
    centre_sd_mm: float = np.inf
    inflation: float = 1.0
    n_blocks: int = 0


def fit_pose_time(camera, obs, points, first_frame: int, rate: float, lag_bounds_ms, drift_bounds_ppm=None,
                  f_scale: float = 1.0) -> PoseTimeFit:
    """Pose, time offset (within ``lag_bounds_ms``, ms) and, with ``drift_bounds_ppm`` (lo, hi), drift of
    ``camera`` on its CameraObservations ``obs`` of the (T, M, 3) mo-cap ``points`` (world mm, NaN
    missing; frame ``first_frame`` first, ``rate`` Hz). Cauchy loss of scale ``f_scale`` px.

    An observation at mo-cap frame ``m`` is compared with the markers at ``m + lag + drift (m - ref)``
    (``ref`` its mean frame, so offset and drift are nearly uncorrelated). With ``obs.groups``, the problem
    is solved twice: the second time each residual weighs by its group's precision at the first solution
    (:func:`group_weights`)."""
    from scipy.optimize import least_squares

    from .extrinsics import _marker_at

    pts = np.asarray(points, float)
    m = np.asarray(obs.mocap_frames, float)
    ref = float(np.mean(m)) if m.size else 0.0
    drift = drift_bounds_ppm is not None
    P = 8 if drift else 7

    def shift(th, frames=m):
        s = th[6] * rate / 1e3
        return s + th[7] * 1e-6 * (frames - ref) if drift else s

    def project(th, dt=0.0):
        X = _marker_at(pts, first_frame, obs.columns, m + shift(th) + dt)
        return camera.with_pose(th[:3], th[3:6]).project(X)

    weight = np.ones(m.size)

    def residuals(th):
        return np.nan_to_num(((project(th) - obs.px) * weight[:, None]).ravel(), nan=0.0)

    bounds = [tuple(lag_bounds_ms)] + ([tuple(drift_bounds_ppm)] if drift else [])
    lo = np.r_[np.full(6, -np.inf), [b[0] for b in bounds]]
    hi = np.maximum(np.r_[np.full(6, np.inf), [b[1] for b in bounds]], lo + 1e-6)
    th0 = np.r_[camera.rvec, camera.tvec, np.clip(0.0, lo[6:], hi[6:] - 1e-7)]
    if not m.size:
        return PoseTimeFit(camera, float(th0[6]), float(th0[7]) if drift else np.nan, np.zeros(0), ref)
    sol = least_squares(residuals, th0, bounds=(lo, hi), loss="cauchy", f_scale=f_scale, x_scale="jac",
                        method="trf", ftol=1e-10, xtol=1e-10)
    if obs.groups is not None:  # each group weighs by its precision, seen in its residuals at the first solution
        weight[:] = group_weights(np.linalg.norm(project(sol.x) - obs.px, axis=1), obs.groups)
        sol = least_squares(residuals, sol.x, bounds=(lo, hi), loss="cauchy", f_scale=f_scale, x_scale="jac",
                            method="trf", ftol=1e-10, xtol=1e-10)
    th = sol.x
    err = np.linalg.norm(project(th) - obs.px, axis=1)
    fit = PoseTimeFit(camera.with_pose(th[:3], th[3:6]), float(th[6]), float(th[7]) if drift else np.nan, err, ref)
    _sigmas(fit, sol, th, err * weight, f_scale, P)
    fit.inflation, fit.n_blocks = _block_inflation(project, th, obs.px, m, err, f_scale, rate, fit.lag_sd_ms)
    inl = np.isfinite(err) & (err < 3 * f_scale)
    if inl.sum() >= 12 and np.unique(obs.columns[inl]).size >= 2:  # errors persist per marker: the sandwich
        X = _marker_at(pts, first_frame, obs.columns[inl], m[inl] + shift(th, m[inl]))
        robust = centre_sd_clustered(fit.camera, X, obs.px[inl], obs.columns[inl], weight[inl])[1]
        fit.centre_sd_mm = max(fit.centre_sd_mm, robust) if np.isfinite(robust) else fit.centre_sd_mm
    root = float(np.sqrt(fit.inflation))
    fit.lag_sd_ms *= root
    fit.drift_sd_ppm *= root
    return fit


#: observations a group needs for a precision of its own (else it takes that of all of them)
GROUP_MIN = 20


def group_weights(errors_px, groups) -> np.ndarray:
    """(N,) weights ``s / s_g``: ``s_g`` the 1-sigma per axis of group ``g`` (``groups`` (N,) int) from its
    median reprojection error (``errors_px`` (N,) px; a 2D error of sigma per axis has median
    ``sigma sqrt(2 ln 2)``), ``s`` the median of ``s_g`` over the observations, so that a typical one
    weighs 1 and the robust loss's scale keeps its meaning. Groups with fewer than :data:`GROUP_MIN`
    finite errors take the pooled 1-sigma."""
    e = np.asarray(errors_px, float)
    g = np.asarray(groups)
    ok = np.isfinite(e)
    pooled = float(np.median(e[ok])) if ok.any() else 1.0
    sd = np.full(e.size, pooled)
    for k in np.unique(g):
        sel = (g == k) & ok
        if sel.sum() >= GROUP_MIN:
            sd[g == k] = float(np.median(e[sel]))
    sd = np.maximum(sd, 1e-3) / np.sqrt(2 * np.log(2))
    return float(np.median(sd)) / sd


def _sigmas(fit: PoseTimeFit, sol, th, err, f_scale: float, P: int) -> None:
    """1-sigmas of the offset (ms), drift (ppm) and centre (mm) from the Jacobian at the solution and the
    inliers' scatter (robust weights in the Jacobian: the inliers are what counts)."""
    from .extrinsics import _centre_jacobian

    J = np.asarray(sol.jac)
    rows = np.abs(J).sum(1) > 0
    e = err[np.isfinite(err)]
    inl = e[e < 3 * f_scale]
    if not inl.size:
        return
    sigma = float(np.sqrt(np.mean(inl ** 2) / 2))  # px per axis
    try:
        cov = np.linalg.inv(J[rows].T @ J[rows]) * sigma ** 2
    except np.linalg.LinAlgError:
        return
    fit.lag_sd_ms = float(np.sqrt(max(cov[6, 6], 0.0)))
    if P == 8:
        fit.drift_sd_ppm = float(np.sqrt(max(cov[7, 7], 0.0)))
    Jc = _centre_jacobian(th)
    fit.centre_sd_mm = float(np.sqrt(max(np.trace(Jc @ cov[:6, :6] @ Jc.T), 0.0)))


def _block_inflation(project, th, px, frames, err, f_scale: float, rate: float, lag_sd_ms: float):
    """(reduced chi-square, stretches): each stretch of :data:`BLOCK_S` read as a time offset of its own
    (linearised: the residuals along the markers' image motion), against the 1-sigma the inliers'
    scatter predicts for it; 1.0 with fewer than 4 stretches or no offset sigma."""
    inl = np.isfinite(err) & (err < 3 * f_scale)
    if not np.isfinite(lag_sd_ms) or inl.sum() < 8:
        return 1.0, 0
    p0 = project(th)
    vel = (project(th, 0.5) - project(th, -0.5))[inl]  # px per mo-cap frame
    r = (p0 - px)[inl]
    sigma2 = float(np.mean(err[inl] ** 2) / 2)
    blk = np.floor((frames[inl] - frames[inl].min()) / (BLOCK_S * rate)).astype(np.int64)
    ok = np.isfinite(vel).all(1) & np.isfinite(r).all(1)
    g = np.bincount(blk[ok], np.sum(vel[ok] * r[ok], 1))
    h = np.bincount(blk[ok], np.sum(vel[ok] ** 2, 1))
    use = h > 0
    if use.sum() < 4:
        return 1.0, int(use.sum())
    delta = -g[use] / h[use]  # frames, each stretch's own offset from the fit
    chi2 = float(np.sum(delta ** 2 * h[use] / sigma2) / (use.sum() - 2))
    return max(chi2, 1.0), int(use.sum())


def centre_sd_clustered(cam, X, px, clusters, weights=None) -> tuple[float, float]:
    """1-sigma of a camera's centre (mm, root of the covariance trace) posed on ``X`` (N, 3) world mm seen at
    ``px`` (N, 2): (from the residuals' RMS as if independent, cluster-robust).

    A marker's detection errors persist while its view (background, neighbours, shading, the video
    coder's blocks) persists, so its observations are not independent; the cluster-robust (sandwich)
    covariance sums the residuals' pull per cluster (``clusters`` (N,) int: one per marker) before
    squaring, so that the claimed sd grows with the errors' correlation instead of shrinking as 1/sqrt(N).
    ``weights`` (N,), optional: each observation's weight in the fit (:func:`group_weights`).
    """
    import cv2

    from .extrinsics import _centre_jacobian

    rvec, tvec = np.ravel(cam.rvec).astype(float), np.ravel(cam.tvec).astype(float)
    proj, jac = cv2.projectPoints(X.astype(np.float64), rvec, tvec, cam.K, cam.dist)
    w = np.ones(len(X)) if weights is None else np.asarray(weights, float)
    w2 = np.repeat(w, 2)  # a weight per row: x and y
    r = (px - proj.reshape(-1, 2)).ravel() * w2
    J = jac[:, :6] * w2[:, None]
    bread = np.linalg.inv(J.T @ J)
    g = (J * r[:, None]).reshape(-1, 2, 6).sum(1)  # (N, 6): each observation's pull
    _, inv = np.unique(np.asarray(clusters), return_inverse=True)
    pulls = np.zeros((inv.max() + 1, 6))
    np.add.at(pulls, inv, g)
    n_g = pulls.shape[0]
    robust = bread @ (pulls.T @ pulls) @ bread * (n_g / max(n_g - 1, 1))  # small-sample factor (CR1)
    naive = bread * (r @ r) / max(r.size - 6, 1)
    Jc = _centre_jacobian(np.concatenate([rvec, tvec]))
    return float(np.sqrt(np.trace(Jc @ naive @ Jc.T))), float(np.sqrt(np.trace(Jc @ robust @ Jc.T)))
