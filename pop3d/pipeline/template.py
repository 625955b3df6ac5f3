"""Keypoint templates: each keypoint's body-frame point from all clicks at once.

For keypoint k of bird b, attached to rigid body j, the unknown is its body-frame
position p (3,). Each annotated frame f has the body pose (R_f, t_f) from the
markers, so a click u_{f,c} in camera c is modelled as

    u_{f,c} = proj_c(R_f p + t_f) + e,

one least-squares problem over every frame and view (no per-frame triangulation,
no 5 mm cut as in the reference). It is solved by generalised Gauss-Newton with
the error model

* click noise: independent, sigma_click px per axis, estimated from how well the
  views of the same frame agree (per-frame triangulation residuals, pooled over
  all keypoints: pose errors do not enter them);
* pose noise: per frame, shared by all views of that frame; from the rigid fit's
  marker noise sigma_m (pooled Kabsch residuals) propagated to the point,
  ``cov(X) = sigma_m^2 (I / n + [q]x L^-1 [q]x^T)`` with q = p - marker centroid and
  L = sum_i (|a_i|^2 I - a_i a_i^T) over the centred template markers.

* time offset: the video -> mo-cap offset found by the search is one more unknown
  shared by every keypoint; its spread (linearised, or from the search's chi-square
  profile when that is wider) is added to each point's covariance
  (:mod:`pop3d.pipeline.template_timing`).

The covariance of p is the inverse of the GLS normal matrix (mm^2) plus that share; its 90%
region is the ellipsoid ``d^T cov^-1 d <= chi2_3(0.9) = 6.25``. Views whose
standardised residual exceeds chi2_2(0.999) are reported as disagreeing and left
out of a second solve.

Each keypoint gets a status from its RMS uncertainty u = sqrt(trace cov) and the
error budget (:class:`TemplateLevels`, docs/pipeline.md): ``good`` (its 90% error
radius within the paper's template error, 5 mm), ``uncertain`` (placed, but its
90% radius is up to twice that) or ``refused`` (not placed, with the reason; also when an
error beyond twice the budget has a probability over 5%, the two-view depth rule of
:mod:`pop3d.pipeline.template_levels`).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.special import chdtrc  # = scipy.stats.chi2.sf(x, k), bit for bit; scipy.stats costs ~1.3 s to import

from ..lens import lens_of, project_jacobian
from .template_files import (  # the files; re-exported here
    GOOD, REFUSED, STATUS_COLUMNS, UNCERTAIN, read_template_json, read_template_status, write_template_json,
    write_template_status)
from .template_noise import BodyNoise, body_noise, click_noise_px, click_triangulation
from .template_timing import long_axis_cause, offset_share
from .template_prior import BODY_PLAN_PRIOR, MAX_KAPPA, BodyPlanPrior, body_plan_prior, combine_prior
from .template_levels import CHI2_3_90, PAPER_TEMPLATE_ERROR_MM, R90_PER_RMS, TemplateLevels, tail_probability

__all__ = ["BodyNoise", "body_noise", "TemplateLevels", "TemplateSolution", "solve_templates",
           "click_triangulation", "click_noise_px",
           "write_template_json", "read_template_json", "write_template_status", "read_template_status",
           "CHI2_3_90", "R90_PER_RMS", "PAPER_TEMPLATE_ERROR_MM", "GOOD", "UNCERTAIN", "REFUSED", "STATUS_COLUMNS"]

_CHI2_2_999 = 13.815510557964274


@dataclass
class TemplateSolution:
    """Solved keypoint templates.

    Attributes
    ----------
    points : (B, K, 3) float64, body mm; NaN where the keypoint cannot be placed
    cov : (B, K, 3, 3) float64, covariance, mm^2
    n_obs : (B, K) int64, views used; n_frames : (B, K) int64, frames used
    rms_px : (B, K) float64, RMS reprojection residual of the used views, px
    residuals : (C, Fa, B, K) float64, reprojection residual per click, px
    used : (C, Fa, B, K) bool, clicks used in the final solve
    sigma_click_px : float, click noise estimate used
    problems : list of str, one message per keypoint that could not be placed or had disagreeing views
    disagreeing : list of dict, {bird, keypoint, camera, frame, residual_px}
    cost : float, total GLS chi-square of the used clicks (NaN when views were rejected)
    status : (B, K) str, ``good`` | ``uncertain`` | ``refused`` (:class:`TemplateLevels`)
    reason : (B, K) str, why (the uncertainty against the levels, or why it is not placed)
    n_clicks : (B, K) int64, clicks given (all frames and views, before any check)
    levels : TemplateLevels used
    p_beyond : (B, K) float64, probability that the point is more than ``levels.beyond_mm`` off
        (:func:`~pop3d.pipeline.template_levels.tail_probability`); NaN where not solved
    offset_sd_frames : float, standard deviation of the video -> mo-cap time offset, mo-cap frames
        (included in ``cov``; NaN when no ``pose_rate`` was given)
    prior : BodyPlanPrior, optional, the body-plan prior combined into ``points`` and ``cov``
        (:mod:`pop3d.pipeline.template_prior`); None when not used
    """

    points: np.ndarray
    cov: np.ndarray
    n_obs: np.ndarray
    n_frames: np.ndarray
    rms_px: np.ndarray
    residuals: np.ndarray
    used: np.ndarray
    sigma_click_px: float
    problems: list = field(default_factory=list)
    disagreeing: list = field(default_factory=list)
    cost: float = float("nan")
    status: np.ndarray | None = None
    reason: np.ndarray | None = None
    n_clicks: np.ndarray | None = None
    levels: TemplateLevels = field(default_factory=TemplateLevels)
    p_beyond: np.ndarray | None = None
    offset_sd_frames: float = float("nan")
    prior: BodyPlanPrior | None = None

    @property
    def placed(self) -> np.ndarray:
        """(B, K) bool: keypoints with a template point (good or uncertain)."""
        return np.isfinite(self.points).all(-1)

    @property
    def uncertainty_mm(self) -> np.ndarray:
        """(B, K) float64: RMS 3D uncertainty sqrt(trace cov), mm."""
        return np.sqrt(np.trace(self.cov, axis1=-2, axis2=-1))

    def mahalanobis2(self, truth) -> np.ndarray:
        """(B, K) squared Mahalanobis distance of true points (B, K, 3) body mm."""
        d = self.points - np.asarray(truth)
        ok = np.isfinite(d).all(-1) & np.isfinite(self.cov).all((-1, -2))
        out = np.full(d.shape[:-1], np.nan)
        out[ok] = np.einsum("ni,ni->n", d[ok], np.linalg.solve(self.cov[ok], d[ok][..., None])[..., 0])
        return out


def _initial(X_frames, R, t):
    """Median over frames of per-frame triangulations moved into the body frame."""
    pb = np.einsum("mfji,mfj->mfi", R, X_frames - t)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p0 = np.nanmedian(pb, axis=1)
    return p0


def _normal_equations(p, R, t, uv, obs, lenses, noise_b, sig_c, full=False):
    """GLS normal matrix H (M,3,3), gradient g (M,3), cost (M,), S (M,Fa,2C,2C), r (M,Fa,2C);
    with ``full`` also d(px)/d(world) Jf (M,Fa,2C,3) and the weights W = S^-1 (M,Fa,2C,2C)."""
    M, Fa, C = obs.shape
    X = np.einsum("mfij,mj->mfi", R, p) + t
    r = np.zeros((M, Fa, C, 2))
    Jx = np.zeros((M, Fa, C, 2, 3))
    for ci, ln in enumerate(lenses):
        u, J, z = project_jacobian(ln, X.reshape(-1, 3))
        o = obs[:, :, ci] & (z.reshape(M, Fa) > 0)
        r[:, :, ci] = np.where(o[..., None], u.reshape(M, Fa, 2) - uv[:, :, ci], 0.0)
        Jx[:, :, ci] = np.where(o[..., None, None], J.reshape(M, Fa, 2, 3), 0.0)
    sigma_m, cen, Linv, nm = noise_b
    q = p - cen
    Q = np.zeros((M, 3, 3))
    Q[:, 0, 1], Q[:, 0, 2], Q[:, 1, 2] = -q[:, 2], q[:, 1], -q[:, 0]
    Q[:, 1, 0], Q[:, 2, 0], Q[:, 2, 1] = q[:, 2], -q[:, 1], q[:, 0]
    Cb = (sigma_m**2)[:, None, None] * (Q @ Linv @ Q.transpose(0, 2, 1) + np.eye(3) / nm[:, None, None])
    Cw = np.einsum("mfij,mjk,mflk->mfil", R, Cb, R)
    Jf = Jx.reshape(M, Fa, 2 * C, 3)
    S = Jf @ Cw @ Jf.transpose(0, 1, 3, 2)
    od = np.repeat(obs, 2, axis=2)
    S = S + np.where(od, sig_c**2, 1.0)[..., None] * np.eye(2 * C)
    W = np.linalg.inv(S)
    Jp = Jf @ R
    rf = r.reshape(M, Fa, 2 * C)
    WJ = W @ Jp
    H = np.einsum("mfai,mfaj->mij", Jp, WJ)
    g = np.einsum("mfai,mfa->mi", WJ, rf)
    cost = np.einsum("mfa,mfab,mfb->m", rf, W, rf)
    return (H, g, cost, S, rf, Jf, W) if full else (H, g, cost, S, rf)


def _bad_frames(r, S, obs, kb, B, K, p_limit=1e-4):
    """(B, NB, Fa) bool: frames whose clicks of one body disagree jointly with its pose.

    Per keypoint and frame the GLS statistic r' S^-1 r (2 per view, pose noise
    included) is summed over the body's keypoints and tested against chi-square.
    """
    M, Fa = r.shape[:2]
    od = np.repeat(obs, 2, axis=2)
    rr = np.where(od, r, 0.0)
    z = np.einsum("mfa,mfab,mfb->mf", rr, np.linalg.inv(S), rr).reshape(B, K, Fa)
    n = (2 * obs.sum(2)).reshape(B, K, Fa)
    NB = int(kb.max()) + 1
    zs = np.stack([z[:, kb == j].sum(1) for j in range(NB)], 1)
    ns = np.stack([n[:, kb == j].sum(1) for j in range(NB)], 1)
    with np.errstate(invalid="ignore"):
        return (ns > 3) & (chdtrc(np.maximum(ns - 3, 1), zs) < p_limit)


def _gls(p, R, t, uv, obs, lenses, noise_b, sig_c, tol=1e-7, iterations=20):
    """Levenberg-Marquardt on every point at once; (p (M, 3), H, S, r) as :func:`_normal_equations`.

    Each point's problem is its own: a point whose accepted step is under ``tol`` mm is
    left as it is from then on, and only the others are evaluated again (each point
    stops at its own tolerance instead of stepping on until the slowest has converged).
    """
    lam = np.full(len(p), 1e-3)
    H, g, cost, S, r = _normal_equations(p, R, t, uv, obs, lenses, noise_b, sig_c)
    p = np.array(p, np.float64)
    act = np.arange(len(p))
    for _ in range(iterations):
        Ha = H[act]
        A = Ha + lam[act, None, None] * (np.einsum("mii->mi", Ha)[:, :, None] * np.eye(3)) + 1e-12 * np.eye(3)
        ok = np.isfinite(A).all((1, 2)) & (obs[act].sum((1, 2)) > 0)
        dp = np.zeros((len(act), 3))
        dp[ok] = -np.linalg.solve(A[ok], g[act][ok][..., None])[..., 0]
        new = _normal_equations(p[act] + dp, R[act], t[act], uv[act], obs[act], lenses,
                                tuple(a[act] for a in noise_b), sig_c)
        better = new[2] <= cost[act]
        won = act[better]
        p[won] += dp[better]
        for a, b in zip((H, g, cost, S, r), new):
            a[won] = b[better]
        lam[act] = np.where(better, lam[act] * 0.3, lam[act] * 10)
        step = np.abs(dp).max(1)
        if step[better].max(initial=0.0) < tol:
            break
        act = act[~(better & (step < tol))]
    return p, H, S, r


def solve_templates(clicks, R, t, keypoint_body, cameras, noise: BodyNoise, birds=None, keypoints=None,
                    frames=None, sigma_click_px: float | None = None, outlier_px: float = 10.0,
                    max_condition: float = 1e8, max_uncertainty_mm: float | None = None,
                    reject: bool = True, levels: TemplateLevels | None = None,
                    tail: bool = True, pose_rate=None, offset_prior_sd: float = np.inf,
                    offset_sd: float = 0.0, triangulation=None, tolerance_mm: float = 1e-7,
                    body_prior: bool | None = None) -> TemplateSolution:
    """Solve every keypoint template from all annotated frames and views.

    Parameters
    ----------
    clicks : (C, Fa, B, K, 2) float64, px; NaN = no click (or not visible)
    R : (Fa, B, NB, 3, 3) float64, body -> world rotation at each annotated frame
    t : (Fa, B, NB, 3) float64, world mm
    keypoint_body : (K,) int, rigid body of each keypoint
    cameras : list of C Camera
    noise : BodyNoise, pose-noise model (:func:`body_noise`)
    birds, keypoints, frames : names and video frame numbers, for messages
    sigma_click_px : float, optional, click noise (default: estimated from the data)
    outlier_px : float, triangulation outlier threshold used for the click-noise estimate
    max_condition : float, larger normal-matrix condition numbers mean "not constrained"
    max_uncertainty_mm : float, optional, refuse level: keypoints less certain than this
        (sqrt trace cov, mm) are not placed (default ``levels.refuse_mm``)
    reject : bool, leave out disagreeing views and solve again
    levels : TemplateLevels, optional, good/refuse levels (default: the error budget, docs/pipeline.md)
    tail : bool, apply the tail rule (P(error > beyond_mm) from the covariance); False leaves
        ``p_beyond`` NaN and judges by ``u`` only (cheaper: the time-offset search needs only the cost)
    pose_rate : (dR (Fa, B, NB, 3, 3), dt (Fa, B, NB, 3)), optional, pose change per mo-cap frame of
        time offset (:func:`pop3d.pipeline.template_timing.pose_rate`): the offset is then one more
        unknown, and its uncertainty is added to every point's covariance
        (:mod:`pop3d.pipeline.template_timing`)
    offset_prior_sd : float, mo-cap frames, prior standard deviation of the offset (inf: none)
    offset_sd : float, mo-cap frames, the offset's spread from the search's chi-square profile
        (:func:`~pop3d.pipeline.template_timing.profile_sd`); the larger of it and the linearised one is used
    triangulation : the clicks' :func:`click_triangulation` (with the same ``outlier_px``), optional: computed
        here when not given
    body_prior : bool, combine each keypoint with the same keypoint of the session's other birds
        (:mod:`pop3d.pipeline.template_prior`; default ``BODY_PLAN_PRIOR``); solves with ``tail=False``
        (the offset search: only ``cost``, which the prior does not change) skip it
    tolerance_mm : float, a point has converged when its accepted step is under this (the time-offset search,
        which needs only ``cost``, uses 1e-5 mm: the cost is then within 1e-8 of its minimum)

    Returns
    -------
    TemplateSolution
    """
    clicks = np.asarray(clicks, np.float64)
    C, Fa, B, K, _ = clicks.shape
    levels = levels or TemplateLevels()
    if max_uncertainty_mm is not None:
        levels = dataclasses.replace(levels, good_mm=min(levels.good_mm, float(max_uncertainty_mm)),
                                     refuse_mm=float(max_uncertainty_mm))
    birds = birds or [str(b) for b in range(B)]
    keypoints = keypoints or [str(k) for k in range(K)]
    frames = list(range(Fa)) if frames is None else [int(f) for f in frames]
    kb = np.asarray(keypoint_body)
    lenses = [lens_of(c) for c in cameras]
    M = B * K
    Rm = R[:, :, kb].transpose(1, 2, 0, 3, 4).reshape(M, Fa, 3, 3)
    tm = t[:, :, kb].transpose(1, 2, 0, 3).reshape(M, Fa, 3)
    uv = clicks.transpose(2, 3, 1, 0, 4).reshape(M, Fa, C, 2)
    pose_ok = np.isfinite(tm).all(-1) & np.isfinite(Rm).all((-1, -2))
    n_clicks = np.isfinite(uv).all(-1).sum((1, 2))
    obs = np.isfinite(uv).all(-1) & pose_ok[..., None]
    uv = np.where(obs[..., None], uv, 0.0)
    Rm = np.where(pose_ok[..., None, None], Rm, np.eye(3))
    tm = np.where(pose_ok[..., None], tm, 0.0)
    sig_est, X_frames, sig_dof = triangulation or click_triangulation(clicks, cameras, outlier_px)
    sig_c = click_noise_px(sig_est if sigma_click_px is None else sigma_click_px)
    sig_dof = np.inf if sigma_click_px is not None else sig_dof  # a given noise is known, an estimate is not
    nb = (noise.sigma_mm[:, kb].reshape(M), noise.centroid[:, kb].reshape(M, 3),
          noise.inertia_inv[:, kb].reshape(M, 3, 3), noise.n_markers[:, kb].reshape(M))
    X_frames = X_frames.transpose(1, 2, 0, 3).reshape(M, Fa, 3)
    p0 = _initial(np.where(pose_ok[..., None], X_frames, np.nan), Rm, tm)
    p0 = np.where(np.isfinite(p0), p0, nb[1])
    p, H, S, r = _gls(p0, Rm, tm, uv, obs, lenses, nb, sig_c, tolerance_mm)
    # disagreeing views: standardised residual per view, then one re-solve without them
    Sv = S.reshape(M, Fa, C, 2, C, 2)[:, :, np.arange(C), :, np.arange(C), :].transpose(1, 2, 0, 3, 4)
    rv = r.reshape(M, Fa, C, 2)
    z2 = np.einsum("mfca,mfcab,mfcb->mfc", rv, np.linalg.inv(Sv), rv)
    bad = obs & (z2 > _CHI2_2_999) & reject
    bad_frames = _bad_frames(r, S, obs & ~bad, kb, B, K) if reject else np.zeros((B, kb.max() + 1, Fa), bool)
    bad |= obs & bad_frames[:, kb].reshape(M, Fa)[..., None]
    if bad.any():
        obs2 = obs & ~bad
        p, H, S, r = _gls(p, Rm, tm, uv, obs2, lenses, nb, sig_c, tolerance_mm)
        r = _normal_equations(p, Rm, tm, uv, obs, lenses, nb, sig_c)[4]  # residuals of every click
    else:
        obs2 = obs
    share = None
    if pose_rate is not None:
        dR, dt = (np.nan_to_num(np.asarray(a, np.float64)) for a in pose_rate)
        dRm = dR[:, :, kb].transpose(1, 2, 0, 3, 4).reshape(M, Fa, 3, 3)
        dtm = dt[:, :, kb].transpose(1, 2, 0, 3).reshape(M, Fa, 3)
        *_, Jf, W = _normal_equations(p, Rm, tm, uv, obs2, lenses, nb, sig_c, full=True)
        share = offset_share(H, Jf, W, Rm, dRm, dtm, p, obs2, _fixed(H, p, obs2.sum((1, 2)), max_condition),
                             offset_prior_sd, offset_sd)
    sol = _finish(p, H, r, obs, obs2, bad, z2, birds, keypoints, frames, cameras, sig_c, max_condition,
                  levels, n_clicks, (B, K, C, Fa), tail, share, sig_dof,
                  tail and (BODY_PLAN_PRIOR if body_prior is None else body_prior), kb)
    sol.offset_sd_frames = np.nan if share is None else share.sd_frames
    for b, j, f in zip(*np.nonzero(bad_frames)):
        sol.problems.append(f"{birds[b]} body {j} frame {frames[f]}: the clicks disagree with the pose as a whole "
                            "(a displaced or swapped marker?); frame left out for that body")
    sol.cost = _robust_cost(S, r, obs2, bad, int(n_clicks.sum() - obs.sum()))
    return sol


def _robust_cost(S, r, used, bad, n_lost) -> float:
    """GLS chi-square ``r' S^-1 r`` of the used clicks (frame by frame, pose noise shared by its views),
    each left-out click counted at the rejection level chi2_2(0.999) and each click without a usable pose
    at its expectation, 2: the time-offset search compares offsets at which different clicks are used,
    and leaving clicks out must not lower the cost.

    S : (M, Fa, 2C, 2C) px^2 from the solve on ``used``; r : (M, Fa, 2C) px; used, bad : (M, Fa, C) bool
    """
    rr = np.where(np.repeat(used, 2, axis=2), r, 0.0)
    chi2 = np.einsum("mfa,mfa->", rr, np.linalg.solve(S, rr[..., None])[..., 0])
    return float(chi2 + _CHI2_2_999 * bad.sum() + 2.0 * n_lost)


def _fixed(H, p, n_obs, max_condition) -> np.ndarray:
    """(M,) bool: points the clicks fix (>= 2 views, positive definite, condition under ``max_condition``)."""
    finite = np.isfinite(H).all((1, 2)) & np.isfinite(p).all(1)
    ev = np.full((len(H), 3), np.nan)
    ev[finite] = np.linalg.eigvalsh(H[finite])
    with np.errstate(invalid="ignore", divide="ignore"):
        cond = ev[:, -1] / np.maximum(ev[:, 0], 1e-300)
        return finite & (n_obs >= 2) & (ev[:, 0] > 0) & (cond < max_condition)


def _finish(p, H, r, obs, used, bad, z2, birds, keypoints, frames, cameras, sig_c, max_condition,
            levels, n_clicks, shape, tail=True, share=None, sigma_dof=np.inf, body_prior=False, keypoint_body=None):
    B, K, C, Fa = shape
    M = B * K
    rn = np.linalg.norm(r.reshape(M, Fa, C, 2), axis=-1)
    n_obs = used.sum((1, 2))
    fixed = _fixed(H, p, n_obs, max_condition)
    cov = np.full((M, 3, 3), np.nan)
    cov[fixed] = np.linalg.inv(H[fixed]) + (0.0 if share is None else share.cov_add[fixed])
    prior = None
    if body_prior:  # the session's other birds as a prior (pop3d.pipeline.template_prior)
        prior = body_plan_prior(p.reshape(B, K, 3), cov.reshape(B, K, 3, 3), fixed.reshape(B, K),
                                spread_max_mm=levels.refuse_mm,  # placeable points estimate the spread
                                keypoint_body=keypoint_body)
        prior = dataclasses.replace(prior, used=prior.used & fixed)  # combined only where the clicks fix it
        p, cov = combine_prior(p, cov, prior, prior.used)
    unc = np.sqrt(np.trace(cov, axis1=1, axis2=2))
    p_beyond = np.full(M, np.nan)
    need = fixed & (unc <= levels.refuse_mm)  # the tail is only needed where u does not refuse already
    if tail:
        p_beyond[need] = tail_probability(cov[need], levels.beyond_mm, dof=sigma_dof)
        p_beyond[fixed & ~need] = 1.0
    limit = np.full(M, levels.max_beyond_p)  # the tail limit; stricter with the prior (template_prior)
    if prior is not None:
        limit[prior.used] = min(levels.max_beyond_p, prior.max_beyond_p)
    vague = fixed & ((unc > levels.refuse_mm) | (np.where(np.isfinite(p_beyond), p_beyond, 0.0) > limit))
    placed = fixed & ~vague
    uncertain = placed & (unc > levels.good_mm)
    pts = np.where(placed[:, None], p, np.nan)
    status = np.where(placed, np.where(uncertain, UNCERTAIN, GOOD), REFUSED).astype(object)
    reason = np.empty(M, dtype=object)
    problems, disagreeing = [], []
    if prior is not None and B >= 2 and not prior.used.any() and prior.kappa.max() > MAX_KAPPA:
        problems.append(f"no body-plan prior: the birds' keypoints differ by {prior.kappa.max():.0%} of their distance "
                        f"from the body origin (> {MAX_KAPPA:.0%}) in their body frames, and moved onto each other "
                        "by their other keypoints they still differ too much: no body plan is shared; every keypoint "
                        "is from its own bird's clicks")

    def with_prior(m):
        return "" if prior is None or not prior.used[m] else "; with the other birds' body-plan prior"

    for m in range(M):
        b, k = divmod(m, K)
        name = f"{birds[b]} {keypoints[k]}"
        nf = int(used[m].any(1).sum())
        if placed[m]:
            lvl = (f"above the good level {levels.good_mm:.2f} mm" if uncertain[m] else
                   f"within the good level {levels.good_mm:.2f} mm")
            reason[m] = f"uncertainty {unc[m]:.2f} mm {lvl} ({n_obs[m]} views, {nf} frames{with_prior(m)})"
        elif n_clicks[m] == 0:
            reason[m] = "not clicked"
        elif n_obs[m] == 0 and not obs[m].any():
            reason[m] = "no usable mo-cap pose at its clicked frames"
            problems.append(f"{name}: {reason[m]}; not placed")
        elif n_obs[m] == 0:
            reason[m] = "every click disagrees with the others"
            problems.append(f"{name}: {reason[m]}; not placed")
        elif vague[m] and unc[m] > levels.refuse_mm:
            reason[m] = (f"uncertainty {unc[m]:.1f} mm > refuse level {levels.refuse_mm:.2f} mm (seen in "
                         f"{n_obs[m]} views of {nf} frames; click it in more views)")
            problems.append(f"{name}: {reason[m]}; not placed")
        elif vague[m]:
            long_axis = float(np.sqrt(np.linalg.eigvalsh(cov[m])[-1]))
            cause, advice = long_axis_cause(share, m, long_axis)
            reason[m] = (f"P(error > {levels.beyond_mm:g} mm) = {100 * p_beyond[m]:.1f}% > "
                         f"{100 * limit[m]:g}% (uncertainty {unc[m]:.1f} mm, {long_axis:.1f} mm along "
                         f"its least-fixed direction: {cause}; seen in {n_obs[m]} views of {nf} frames; {advice})")
            problems.append(f"{name}: {reason[m]}; not placed")
        else:
            reason[m] = ("clicked in one view of one frame only" if n_obs[m] < 2 else
                         "the clicks do not fix the point (rays nearly parallel / one view with little motion)")
            problems.append(f"{name}: {reason[m]}; not placed")
        for f, c in zip(*np.nonzero(bad[m])):
            disagreeing.append({"bird": birds[b], "keypoint": keypoints[k], "camera": cameras[c].name or str(c),
                                "frame": frames[f], "residual_px": float(rn[m, f, c]),
                                "z2": float(z2[m, f, c])})
            problems.append(f"{name}: click in {cameras[c].name or c} frame {frames[f]} disagrees "
                            f"({rn[m, f, c]:.1f} px); left out")
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.where(used, rn**2, 0.0).sum((1, 2)) / np.maximum(n_obs, 1))
    res = np.where(obs, rn, np.nan).reshape(B, K, Fa, C).transpose(3, 2, 0, 1)
    keep_cov = fixed  # refused for vagueness: the covariance says how vague (reported, not used)
    cov[~keep_cov] = np.nan
    return TemplateSolution(points=pts.reshape(B, K, 3), cov=cov.reshape(B, K, 3, 3),
                            n_obs=n_obs.reshape(B, K), n_frames=used.any(2).sum(1).reshape(B, K),
                            rms_px=np.where(n_obs > 0, rms, np.nan).reshape(B, K), residuals=res,
                            used=used.reshape(B, K, Fa, C).transpose(3, 2, 0, 1), sigma_click_px=sig_c,
                            problems=problems, disagreeing=disagreeing, status=status.reshape(B, K),
                            reason=reason.reshape(B, K), n_clicks=np.asarray(n_clicks).reshape(B, K),
                            levels=levels, p_beyond=p_beyond.reshape(B, K), prior=prior)

