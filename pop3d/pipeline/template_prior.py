"""Body-plan prior of a keypoint template: the same keypoint on the session's other birds.

Birds of one species (and of one session) carry a keypoint at nearly the same place
in their rigid body's frame; they differ mostly by size. So a keypoint that the clicks
fix poorly along one axis (two views at a small angle, :mod:`pop3d.pipeline.template_levels`)
can borrow from the other birds' templates of that keypoint. For bird b, keypoint k:

* the others' clicks-only templates p_o (covariances C_o) of k, o != b (only points the
  clicks fix by themselves);
* the between-bird spread of a keypoint at ``m`` (mm from its body's origin), estimated from
  the session's templates themselves (method of moments, pooled over every keypoint with two
  or more birds), split into the direction along ``m`` (size: ``kappa_r^2 m m'``) and across it
  (shape: ``kappa_t^2 (|m|^2 I - m m')``)::

      S_k = sum_b |P_r (p_bk - mean_k)|^2 ,  E S_k = (n_k - 1) kappa_r^2 |m_k|^2 + (1 - 1/n_k) sum_b tr(P_r C_bk)

  (and the same across, with two axes), so ``kappa_r^2 = sum_k (S_k - noise_k) / sum_k (n_k - 1) |m_k|^2``
  (0 when negative); ``T_k = kappa_r^2 m m' + kappa_t^2 (|m|^2 I - m m')``;
* the prior ``N(mu, P)``: mu the mean of the p_o weighted by ``(C_o + T_k)^-1``,
  ``P = T_k + (sum_o (C_o + T_k)^-1)^-1``, combined with the clicks' estimate
  ``N(p, C)`` as a Gaussian prior in the least squares (information added):

      cov' = (C^-1 + P^-1)^-1,   p' = cov' (C^-1 p + P^-1 mu).

A keypoint the clicks fix well (C small against P) barely moves: its shift is
``cov' P^-1 (mu - p)``, a fraction ~ C / P of the difference. The prior is left out when
fewer than ``min_dof`` differences estimate the spread (one bird; too few keypoints) or when the
birds differ by more than ``MAX_KAPPA`` (25%: their body frames share no body plan), and the
template's side file states it (mean, spread, kappa) for every keypoint that used it.
A keypoint combined with the prior is refused when its probability of an error beyond 2 E is over
``PRIOR_MAX_BEYOND_P`` (1%; 5% without the prior, :mod:`pop3d.pipeline.template_levels`): the
tail limit is the trade-off between the share placed and the count beyond 2 E, and with the
prior a 1% limit still placed 96% of the development sessions' keypoints clicked by two or
more cameras (5%: 97%), while the expected count beyond 10 mm fell from 0.17 to 0.10 per
20 sessions (docs/pipeline.md, "The body-plan prior"). The other birds' errors share the time offset's error (:mod:`pop3d.pipeline.template_timing`);
that correlation is ignored here (it is small against the spread).

Body frames that differ between birds (mo-cap objects defined about each bird's own markers,
as ``pop3d assemble`` writes them) fail the ``MAX_KAPPA`` test as they stand. Then, given each
keypoint's body, every other bird is moved into bird b's frame by a similarity fit on the body's
other keypoints, leaving out the one predicted (:mod:`pop3d.pipeline.template_align`; the fit's
uncertainty joins the moved point's covariance); the spread, now a shape difference after size
and pose are taken out, is isotropic, ``T = tau^2 I``, estimated from those leave-one-out
differences as above (``E |d|^2 / 2 = 3 tau^2 + tr(V) / 2``, at +1 standard error), and the prior
is used when ``tau`` is within ``MAX_KAPPA`` of the bodies' size (the RMS distance of a body's
keypoints from their centroid); the side file says ``frames_aligned`` and ``spread_mm``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .template_align import aligned_point

__all__ = ["BODY_PLAN_PRIOR", "BodyPlanPrior", "body_plan_prior", "combine_prior"]

#: default of ``solve_templates(body_prior=...)``: use the session's other birds as a prior
BODY_PLAN_PRIOR = True
#: the between-bird spread used is its estimate plus this many standard errors
SPREAD_Z = 1.0
#: birds whose keypoints differ by more than this relative spread share no body plan: no prior
MAX_KAPPA = 0.25
#: tail limit of keypoints combined with the prior: refused when P(error > 2 E) is over this (5% without it)
PRIOR_MAX_BEYOND_P = 0.01


@dataclass(frozen=True)
class BodyPlanPrior:
    """The prior of every keypoint (B birds x K keypoints flattened to M = B K).

    Attributes
    ----------
    mean : (M, 3) float64, body mm (each bird's own frame); NaN where no prior
    cov : (M, 3, 3) float64, mm^2; NaN where no prior
    used : (M,) bool, a prior exists
    kappa : (2,) float64, relative between-bird spread along / across the keypoint's direction
        from its body's origin (sd per mm of distance)
    dof : (2,) float64, degrees of freedom of the two spread estimates
    max_beyond_p : float, tail limit of the keypoints that used the prior (``PRIOR_MAX_BEYOND_P``)
    spread_mm : float, with the other birds moved into each bird's frame by a similarity fit on their other
        keypoints (the frames as given share no body plan): the between-bird spread per axis, mm, isotropic
        (``kappa`` then holds it relative to the bodies' size, twice); NaN when the frames were used as given
    """

    mean: np.ndarray
    cov: np.ndarray
    used: np.ndarray
    kappa: np.ndarray
    dof: np.ndarray
    max_beyond_p: float = PRIOR_MAX_BEYOND_P
    spread_mm: float = np.nan

    @property
    def frames_aligned(self) -> bool:
        """The other birds were moved into each bird's frame (the frames as given share no body plan)."""
        return bool(np.isfinite(self.spread_mm))

    def to_dict(self) -> dict:
        rule = ("prior of bird b's keypoint k: the other birds' templates of k, weighted by (C + T)^-1, "
                "with the between-bird spread T = kappa_along^2 m m' + kappa_across^2 (|m|^2 I - m m') "
                "(m: the keypoint's mean position in its body frame), estimated from this session's "
                "templates; combined with the clicks as a Gaussian prior; a keypoint that used it is "
                "refused when P(|error| > beyond_mm) > max_beyond_p (this one, not the levels')")
        if self.frames_aligned:
            rule = ("prior of bird b's keypoint k: the other birds' templates of k moved into b's body frame by a "
                    "similarity fit on their other keypoints of that body (leave-one-out; the fit's uncertainty "
                    "added), weighted by (C + T)^-1, with the between-bird spread T = spread_mm^2 I estimated from "
                    "this session's leave-one-out differences (kappa: spread_mm over the bodies' size); combined "
                    "with the clicks as a Gaussian prior; a keypoint that used it is refused when "
                    "P(|error| > beyond_mm) > max_beyond_p (this one, not the levels')")
        return {"kappa_along": round(float(self.kappa[0]), 5), "kappa_across": round(float(self.kappa[1]), 5),
                "dof": [float(d) for d in self.dof], "max_beyond_p": self.max_beyond_p,
                "frames_aligned": self.frames_aligned,
                **({"spread_mm": round(float(self.spread_mm), 3)} if self.frames_aligned else {}),
                "rule": rule}


def _spread(p, cov, have, z: float):
    """(kappa (2,), dof (2,), m (K, 3)): the between-bird spread along / across each keypoint's mean position,
    each at its moment estimate plus ``z`` standard errors (a few birds estimate it poorly: a spread taken too
    small would make the prior, and so the templates' covariances, too confident).

    p : (B, K, 3) mm, cov : (B, K, 3, 3) mm^2, have : (B, K) bool (clicks-only points that are fixed)
    """
    n = have.sum(0)
    w = have[..., None]
    m = np.where(n[:, None] > 0, (np.where(w, p, 0.0)).sum(0) / np.maximum(n, 1)[:, None], np.nan)
    ok = (n >= 2) & np.isfinite(m).all(1) & (np.linalg.norm(np.nan_to_num(m), axis=1) > 0)
    kappa, dof = np.zeros(2), np.zeros(2)
    if not ok.any():
        return kappa, dof, m
    mk, nk = m[ok], n[ok]
    u = mk / np.linalg.norm(mk, axis=1)[:, None]
    along = np.einsum("ki,kj->kij", u, u)
    d = np.where(w[:, ok], p[:, ok] - mk, 0.0)  # (B, k, 3)
    Cb = np.where(have[:, ok, None, None], np.nan_to_num(cov[:, ok]), 0.0)
    r2 = (mk**2).sum(1)
    for i, (Pr, axes) in enumerate(zip((along, np.eye(3) - along), (1, 2))):  # along m (1 axis), across (2)
        nu = axes * (nk - 1)  # degrees of freedom of each keypoint's scatter
        scatter = np.einsum("bki,kij,bkj->k", d, Pr, d)
        noise = (1.0 - 1.0 / nk) * np.einsum("kij,bkji->k", Pr, Cb)
        k2 = max(0.0, float((scatter - noise).sum()) / float((nu * r2).sum()))
        se = np.sqrt(float((2.0 * (k2 * nu * r2 + noise) ** 2 / nu).sum())) / float((nu * r2).sum())
        dof[i], kappa[i] = float(nu.sum()), np.sqrt(k2 + z * se)
    return kappa, dof, m


def _spread_matrix(m, kappa) -> np.ndarray:
    """(..., 3, 3) mm^2 between-bird spread ``T`` of keypoints at (..., 3) ``m`` (module text)."""
    u2 = np.einsum("...i,...j->...ij", m, m)
    r2 = np.einsum("...i,...i->...", m, m)[..., None, None]
    return kappa[0] ** 2 * u2 + kappa[1] ** 2 * (r2 * np.eye(3) - u2)


def _combined(sources, T):
    """(mean (3,), cov (3, 3)) of the prior from ``sources`` [(mean (3,), cov (3, 3))], spread ``T`` (3, 3)."""
    Wo = np.linalg.inv(np.stack([c for _, c in sources]) + T)
    info = Wo.sum(0)
    mean = np.linalg.solve(info, np.einsum("oij,oj->i", Wo, np.stack([q for q, _ in sources])))
    return mean, T + np.linalg.inv(info)


def _prior_as_given(p, cov, have, kappa):
    """(mean (B, K, 3), cov (B, K, 3, 3)): every bird's prior from the others' points in the frames as given."""
    B, K = have.shape
    n = have.sum(0)
    m = np.where(have[..., None], p, 0.0).sum(0) / np.maximum(n, 1)[:, None]  # (K, 3) where n > 0
    mean, pc = np.full((B, K, 3), np.nan), np.full((B, K, 3, 3), np.nan)
    for k in np.nonzero(n >= 1)[0]:
        T = _spread_matrix(m[k], kappa)
        for b in range(B):
            others = [(p[o, k], cov[o, k]) for o in range(B) if o != b and have[o, k]]
            if others:
                mean[b, k], pc[b, k] = _combined(others, T)
    return mean, pc


def _moved(p, cov, have, keypoint_body, tau_mm: float | None = None) -> dict:
    """{(b, o, k): AlignedPoint}: bird o's keypoint k in bird b's frame (leave-one-out fits on the others of
    its body; ``tau_mm`` the between-bird spread per axis, when known, weighs the fits)."""
    B, K = have.shape
    kb = np.asarray(keypoint_body)
    spread = None if tau_mm is None else (lambda js: np.broadcast_to(tau_mm**2 * np.eye(3), (len(js), 3, 3)))
    out = {}
    for b in range(B):
        for o in range(B):
            for k in range(K):
                if o != b and have[o, k]:
                    a = aligned_point(p, cov, have, np.nonzero(kb == kb[k])[0], b, o, k, spread)
                    if a is not None:
                        out[b, o, k] = a
    return out


def _aligned_spread(p, cov, have, moved: dict, z: float) -> tuple[float, float]:
    """(tau_mm, dof): the between-bird spread per axis, isotropic, from the leave-one-out differences of every
    pair of birds (b < o) in b's frame, ``|d|^2 / 2`` with ``E = 3 tau^2 + tr(V) / 2`` (V: both points'
    covariances, the fit's included), at its moment estimate plus ``z`` standard errors."""
    rows = [(p[b, k] - a.mean, cov[b, k] + a.cov) for (b, o, k), a in moved.items() if b < o and have[b, k]]
    if not rows:
        return np.inf, 0.0
    d, V = (np.stack(x) for x in zip(*rows))
    scatter, noise = 0.5 * (d**2).sum(1), 0.5 * np.trace(V, axis1=1, axis2=2)
    n = len(rows)
    t2 = max(0.0, float((scatter - noise).sum()) / (3.0 * n))
    se = np.sqrt(float((2.0 * (3.0 * t2 + noise) ** 2 / 3.0).sum())) / (3.0 * n)
    return float(np.sqrt(t2 + z * se)), 3.0 * n


def _body_size_mm(p, have, keypoint_body) -> float:
    """Median over birds and bodies of the RMS distance of a body's fixed keypoints from their centroid, mm."""
    kb = np.asarray(keypoint_body)
    sizes = []
    for b in range(have.shape[0]):
        for j in np.unique(kb):
            q = p[b, (kb == j) & have[b]]
            if len(q) >= 2:
                sizes.append(float(np.sqrt(((q - q.mean(0)) ** 2).sum(1).mean())))
    return float(np.median(sizes)) if sizes else np.nan


def _prior_aligned(p, cov, have, moved: dict, tau_mm: float):
    """(mean (B, K, 3), cov (B, K, 3, 3)): every bird's prior from the others moved into its frame."""
    B, K = have.shape
    mean, pc = np.full((B, K, 3), np.nan), np.full((B, K, 3, 3), np.nan)
    sources: dict = {}
    for (b, _, k), a in moved.items():
        sources.setdefault((b, k), []).append((a.mean, a.cov))
    T = tau_mm**2 * np.eye(3)
    for (b, k), others in sources.items():
        mean[b, k], pc[b, k] = _combined(others, T)
    return mean, pc


def _aligned(p, cov, have, sharp, keypoint_body, min_dof, z, max_kappa):
    """(mean, cov, tau_mm, relative spread, dof) of the prior with the others moved into each bird's frame,
    mean / cov None when the spread is not estimated by ``min_dof`` or is over ``max_kappa`` of the body's size."""
    first = _moved(p, cov, have, keypoint_body)
    tau, dof = _aligned_spread(p, cov, sharp, {key: a for key, a in first.items() if sharp[key[1], key[2]]}, z)
    rel = tau / _body_size_mm(p, sharp, keypoint_body)
    if not (dof >= min_dof and rel <= max_kappa):
        return None, None, tau, rel, dof
    mean, pc = _prior_aligned(p, cov, have, _moved(p, cov, have, keypoint_body, tau), tau)
    return mean, pc, tau, rel, dof


def body_plan_prior(p, cov, have, min_dof: float = 5.0, z: float = SPREAD_Z,
                    max_kappa: float = MAX_KAPPA, spread_max_mm: float = np.inf,
                    keypoint_body=None) -> BodyPlanPrior:
    """Leave-one-bird-out prior of every keypoint from the session's other birds (module docstring).

    Parameters
    ----------
    p : (B, K, 3) float64, clicks-only templates, body mm
    cov : (B, K, 3, 3) float64, their covariances, mm^2
    have : (B, K) bool, points the clicks fix by themselves (the others are not used)
    min_dof : float, no prior when the spread along a keypoint's direction has fewer degrees of freedom
    z : float, the spread used is its estimate plus ``z`` standard errors
    max_kappa : float, no prior when the birds differ by more than this (relative spread along or across):
        their body frames do not share a body plan (e.g. mo-cap objects defined per bird)
    spread_max_mm : float, only points with ``sqrt(trace cov)`` up to this estimate the spread (a point
        tens of mm uncertain says nothing about how birds differ, and its noise would swamp the estimate;
        it is still a prior source, weighted by ``(C + T)^-1``)
    keypoint_body : (K,) int, optional, each keypoint's rigid body: when the frames as given fail
        ``max_kappa``, the other birds are moved into each bird's frame by similarity fits on the body's
        other keypoints (:mod:`pop3d.pipeline.template_align`) and tested again

    Returns
    -------
    BodyPlanPrior (flattened to M = B K)
    """
    p, cov, have = np.asarray(p, np.float64), np.asarray(cov, np.float64), np.asarray(have, bool)
    B, K = have.shape
    sharp = have & (np.sqrt(np.trace(np.nan_to_num(cov, nan=np.inf), axis1=-2, axis2=-1)) <= spread_max_mm)
    kappa, dof, _ = _spread(p, cov, sharp, z)
    mean, pc = np.full((B, K, 3), np.nan), np.full((B, K, 3, 3), np.nan)
    tau = np.nan
    if dof[0] >= min_dof and kappa.max() <= max_kappa:
        mean, pc = _prior_as_given(p, cov, have, kappa)
    elif keypoint_body is not None and B >= 2:
        m_al, c_al, tau_al, rel, d_al = _aligned(p, cov, have, sharp, keypoint_body, min_dof, z, max_kappa)
        if m_al is not None:
            mean, pc, tau, kappa, dof = m_al, c_al, tau_al, np.array([rel, rel]), np.array([d_al, d_al])
    used = np.isfinite(mean).all(-1).reshape(-1)
    return BodyPlanPrior(mean.reshape(-1, 3), pc.reshape(-1, 3, 3), used, kappa, dof, spread_mm=tau)


def combine_prior(p, cov, prior: BodyPlanPrior, where):
    """Posterior (p', cov') of the points ``where & prior.used``; the others unchanged.

    p : (M, 3) mm, cov : (M, 3, 3) mm^2, where : (M,) bool
    """
    p, cov = np.array(p, np.float64), np.array(cov, np.float64)
    sel = np.asarray(where, bool) & prior.used
    if sel.any():
        Ci, Pi = np.linalg.inv(cov[sel]), np.linalg.inv(prior.cov[sel])
        post = np.linalg.inv(Ci + Pi)
        p[sel] = np.einsum("mij,mj->mi", post, np.einsum("mij,mj->mi", Ci, p[sel])
                           + np.einsum("mij,mj->mi", Pi, prior.mean[sel]))
        cov[sel] = 0.5 * (post + post.transpose(0, 2, 1))
    return p, cov
