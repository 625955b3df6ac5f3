"""The line ``mocap_frame = a + b * video_frame`` fitted to matched LED flashes.

Two kinds of fit:

* on point onsets (:func:`fit_pairs`: least squares with outlier removal;
  :func:`feasible_centre`: the centre of the region where every mo-cap onset
  lies within its frame);
* on **edge intervals** (:func:`fit_edges`): each switch-on and switch-off of
  the LED is known to lie in an interval of video frames (a partly lit frame
  times it to a fraction of a frame; a frame boundary in the shutter's dead time
  only to that gap) and in an interval of mo-cap frames (between the last dark
  and the first lit sample). Every line through all the boxes is consistent with
  the data: the fit is the mean of that polygon in (offset, rate) weighted by
  what clocks do (:data:`CLOCK_PRIOR_SD_PPM`, :func:`drift_posterior`), its
  spread says how well the drift is known, and the clocks' bound
  (``max_drift_ppm``) closes it when the flashes are too few to.

Units: video frames (0-based, fractional) and mo-cap file frame numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["fit_pairs", "feasible_centre", "polygon_centroid", "bound_drift", "EdgeFit", "fit_edges",
           "fit_offset_edges", "edge_rows", "rivals_on_edges", "fit_candidate_on_edges", "EDGE_MISS_FRAMES",
           "CLOCK_PRIOR_SD_PPM", "CLAIM_SIGMAS", "drift_posterior", "combine_drift"]

#: mo-cap frames by which the best line may miss an LED edge's box before the edges count as inconsistent
EDGE_MISS_FRAMES = 0.1

#: 1-sigma (ppm) of the drift between a camera's clock and the mo-cap's before anything is measured: the
#: Gaussian prior of :func:`drift_posterior`. Both are quartz crystal clocks; a common crystal is sold at
#: +-20 to +-50 ppm frequency tolerance at 25 C plus +-20 to +-50 ppm stability over its temperature range
#: (e.g. the HC-49 and 3.2x2.5 mm SMD crystal datasheets of Abracon, Epson, NDK), so one clock is within
#: about +-50 ppm and the difference of two independent ones has a 1-sigma near 35 ppm. (The simulator
#: draws the drift uniformly in +-60 ppm, 1-sigma 34.6, ``pop3d.synth.timing.make_clocks``.) The hard
#: bound stays ``max_drift_ppm`` (200: what any clock can do).
CLOCK_PRIOR_SD_PPM = 35.0

#: a drift is identified (the data, not the prior, decide it) when this many 1-sigmas are within the claim ppm
CLAIM_SIGMAS = 3.0


def fit_pairs(v, m):
    """Least squares ``m = a + b v`` with outlier removal; returns a, b, keep mask.

    The outliers are judged against a robust line first (Theil-Sen: the median of the pairwise slopes),
    so that one flash timed frames off (a bird over the LED at its switch-on) neither drags the line
    nor inflates the scatter it is judged by; then least squares on the rest, twice."""
    v, m = np.asarray(v, float), np.asarray(m, float)
    keep = np.ones(v.size, bool)
    a, b = _theil_sen(v, m)
    for _ in range(2):
        res = m - (a + b * v)
        keep = np.abs(res - np.median(res[keep])) < 5 * _robust_sigma(res[keep])
        if keep.sum() < 2:
            keep[:] = True
        A = np.stack([np.ones(keep.sum()), v[keep]], axis=1)
        (a, b), *_ = np.linalg.lstsq(A, m[keep], rcond=None)
        if keep.all():
            break
    res = m - (a + b * v)
    return float(a), float(b), keep & (np.abs(res) < 5 * _robust_sigma(res[keep]))


def _robust_sigma(res) -> float:
    """1.4826 x the median absolute deviation of ``res`` (frames), at least 0.3 frames."""
    return max(1.4826 * float(np.median(np.abs(res - np.median(res)))), 0.3)


def _theil_sen(v, m):
    """(a, b) of the Theil-Sen line: b the median slope over all pairs of points, a the median offset."""
    if v.size < 3:
        b = (m[-1] - m[0]) / (v[-1] - v[0]) if v.size == 2 and v[-1] != v[0] else 0.0
        return float(np.median(m - b * v)), float(b)
    i, j = np.triu_indices(v.size, 1)
    dv = v[j] - v[i]
    ok = dv != 0
    b = float(np.median((m[j] - m[i])[ok] / dv[ok])) if ok.any() else 0.0
    return float(np.median(m - b * v)), b


def feasible_centre(v, m, a, b, slack: float = 0.1):
    """Centre of the (a, b) region where every mo-cap onset lies within its frame.

    Mo-cap onsets are quantised to whole frames (uniform errors): the region
    ``|m_k - a - b v_k| <= e`` for ``e`` just above its minimax value is a
    polygon whose centroid is a sharper estimate than least squares.
    Returns (a, b, e) with ``e`` the minimax error (inf if it fails).
    """
    v, m = np.asarray(v, float), np.asarray(m, float)
    rows = np.stack([v, v, m, m], axis=1)
    fit = _polygon_fit(rows, None, slack)
    if fit is None:
        return a, b, np.inf
    return fit[0], fit[1], fit[2]


def polygon_centroid(pts):
    """Centroid (2,) of a convex polygon given by its (N, 2) vertices in order (its mean vertex when
    it has no area)."""
    ref = pts.mean(axis=0)  # moments about a point inside: no cancellation far from the origin
    x, y = (pts - ref).T
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    if abs(area) < 1e-15:
        return ref
    return np.array([np.sum((x + x1) * cross), np.sum((y + y1) * cross)]) / (6 * area) + ref


def _polygon_fit(rows, b_bounds, slack):
    """The polygon of lines ``m = a + b v`` through every box of ``rows`` (vlo, vhi, mlo, mhi).

    Returns (a, b, e, vertices (P, 2) as (a, b)) or None, (a, b) the polygon's centroid; ``e``
    is how far (mo-cap frames) the best line misses the farthest box (0 when one fits all);
    the polygon is taken with every box widened by ``e + slack``.
    """
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    vlo, vhi, mlo, mhi = (np.asarray(c, float) for c in rows.T)
    vc = float(np.mean(vlo + vhi)) / 2
    scale = max(float(np.ptp(np.concatenate([vlo, vhi]))), 1.0)
    xlo, xhi = (vlo - vc) / scale, (vhi - vc) / scale  # m = p0 + p1 x with p0 = a + b vc, p1 = b scale
    one = np.ones_like(xlo)
    A = np.vstack([np.stack([one, xlo], 1), np.stack([-one, -xhi], 1)])  # p0 + p1 xlo <= mhi; -(p0 + p1 xhi) <= -mlo
    rhs = np.concatenate([mhi, -mlo])
    E = np.ones((A.shape[0], 1))
    if b_bounds is not None:
        A = np.vstack([A, [[0, 1], [0, -1]]])
        rhs = np.concatenate([rhs, [b_bounds[1] * scale, -b_bounds[0] * scale]])
        E = np.vstack([E, [[0], [0]]])
    sol = linprog([0, 0, 1], A_ub=np.hstack([A, -E]), b_ub=rhs, bounds=[(None, None), (None, None), (0, None)],
                  method="highs")
    if not sol.success:
        return None
    e = float(sol.x[2])
    rhs_e = rhs + (e + slack) * E[:, 0]
    norm = np.linalg.norm(A, axis=1)  # Chebyshev centre: an interior point for the intersection
    cheb = linprog([0, 0, -1], A_ub=np.hstack([A, norm[:, None]]), b_ub=rhs_e,
                   bounds=[(None, None), (None, None), (0, None)], method="highs")
    if not cheb.success or cheb.x[2] <= 0:
        return None
    try:
        poly = HalfspaceIntersection(np.hstack([A, -rhs_e[:, None]]), cheb.x[:2])
        pts = poly.intersections[ConvexHull(poly.intersections).vertices]
    except Exception:  # degenerate region (qhull)
        return None
    to_ab = np.array([[1.0, -vc / scale], [0.0, 1.0 / scale]])  # (a, b) = to_ab @ (p0, p1)
    a, b = to_ab @ polygon_centroid(pts)
    return float(a), float(b), e, pts @ to_ab.T


def drift_posterior(pts, b0: float, prior_sd_ppm: float = CLOCK_PRIOR_SD_PPM, n: int = 400):
    """Mean (offset, rate) of the lines in a convex polygon, weighted by a Gaussian prior on the drift.

    The edges say only which lines are possible (every one in the polygon equally: the boxes' errors are
    uniform), the clocks what drifts are likely (0 +- ``prior_sd_ppm``, :data:`CLOCK_PRIOR_SD_PPM`), so the
    posterior is the prior restricted to the polygon: its mean is right on average and never leaves the
    polygon, and a polygon the flashes close tightly is hardly moved by the prior. Sliced at ``n`` rates.

    Parameters
    ----------
    pts : (P, 2) float, the polygon's vertices in order, (a mo-cap frames, b mo-cap frames per video frame).
    b0 : float, the nominal rate (drift 0).

    Returns
    -------
    (a, b, drift_ppm, drift_sd_ppm): the posterior means and the drift's posterior 1-sigma.
    """
    pts = np.asarray(pts, float)
    av, bv = pts[:, 0], pts[:, 1]
    a1, b1 = np.roll(av, -1), np.roll(bv, -1)
    db = b1 - bv
    ok = np.abs(db) > 0
    if not ok.any():
        c = pts.mean(axis=0)
        return float(c[0]), float(c[1]), (float(c[1]) / b0 - 1) * 1e6, 0.0
    bs = bv.min() + (np.arange(n) + 0.5) / n * np.ptp(bv)
    t = (bs[:, None] - bv[None, ok]) / db[None, ok]
    a_at = av[None, ok] + t * (a1 - av)[None, ok]
    inside = (t >= -1e-12) & (t <= 1 + 1e-12)
    lo, hi = np.where(inside, a_at, np.inf).min(axis=1), np.where(inside, a_at, -np.inf).max(axis=1)
    length = np.where(np.isfinite(lo) & np.isfinite(hi), np.maximum(hi - lo, 0.0), 0.0)
    drift = (bs / b0 - 1) * 1e6
    logw = -0.5 * (drift / prior_sd_ppm) ** 2
    w = length * np.exp(logw - logw.max())
    if not w.sum() > 0:
        c = polygon_centroid(pts)
        return float(c[0]), float(c[1]), (float(c[1]) / b0 - 1) * 1e6, float(np.ptp(drift)) / np.sqrt(12)
    w = w / w.sum()
    mid = np.where(length > 0, 0.5 * (lo + hi), 0.0)
    b, d = float(np.sum(w * bs)), float(np.sum(w * drift))
    sd = float(np.sqrt(np.sum(w * (drift - d) ** 2) + (np.ptp(drift) / n) ** 2 / 12))
    return float(np.sum(w * mid)), b, d, sd


def combine_drift(measured_ppm: float, measured_sd_ppm: float, prior_ppm: float, prior_sd_ppm: float):
    """(drift, 1-sigma) ppm: a Gaussian measurement combined with a Gaussian prior (precision-weighted);
    an infinite or NaN measured 1-sigma leaves the prior."""
    if not np.isfinite(measured_sd_ppm) or not np.isfinite(measured_ppm):
        return float(prior_ppm), float(prior_sd_ppm)
    if measured_sd_ppm <= 0:
        return float(measured_ppm), 0.0
    wm, wp = 1.0 / measured_sd_ppm ** 2, 1.0 / prior_sd_ppm ** 2
    return float((wm * measured_ppm + wp * prior_ppm) / (wm + wp)), float(np.sqrt(1.0 / (wm + wp)))


@dataclass
class EdgeFit:
    """Result of :func:`fit_edges`.

    Attributes
    ----------
    a, b : float, ``mocap_frame = a + b * video_frame``: the mean of the consistent lines weighted by the
        clocks' prior on the drift (:func:`drift_posterior`).
    miss : float, mo-cap frames by which the best line misses the farthest edge (0: all consistent).
    drift_ppm : float, of ``b`` against the nominal rates (the posterior mean).
    drift_sd_ppm : float, its posterior 1-sigma (the edges and the clocks' prior together).
    drift_halfwidth_ppm : float, half the range of drifts any consistent line has.
    bounded_by_clocks : bool, the polygon touches the clocks' bound (the flashes alone leave it open).
    n_edges : int, edges used.
    kept : (N,) bool, the edges used (the others were dropped as outliers).
    drift_range_ppm : (lo, hi) float, the drifts of the consistent lines.
    polygon_drift_ppm : float, the polygon's centroid's drift (the edges alone, no prior).
    """

    a: float
    b: float
    miss: float
    drift_ppm: float
    drift_sd_ppm: float
    drift_halfwidth_ppm: float
    bounded_by_clocks: bool
    n_edges: int
    kept: np.ndarray
    drift_range_ppm: tuple = (-np.inf, np.inf)
    polygon_drift_ppm: float = np.nan


def fit_edges(rows, fps: float, rate: float, max_drift_ppm: float = 200.0, slack: float = 0.01,
              miss_tol: float = 0.1, prior_sd_ppm: float = CLOCK_PRIOR_SD_PPM):
    """Fit ``mocap = a + b video`` to edge intervals, the drift held within ``max_drift_ppm``.

    Parameters
    ----------
    rows : (N, 4) float, per edge (video lo, video hi, mo-cap lo, mo-cap hi): video frames and mo-cap
        frame numbers between which that switch-on or switch-off happened.
    fps, rate : nominal video and mo-cap rates, Hz.
    max_drift_ppm : what clocks can drift.
    slack : mo-cap frames added to every box (numerical room, 0.1 ms at 100 Hz).
    miss_tol : mo-cap frames; while the best line misses an edge's box by more, the farthest edge is
        dropped (a bird in the LED box during an edge), up to a tenth of the edges.
    prior_sd_ppm : the clocks' prior 1-sigma on the drift (:func:`drift_posterior`).

    Returns
    -------
    EdgeFit, or None when the polygon cannot be built (fewer than 2 edges, degenerate).
    """
    rows = np.asarray(rows, float).reshape(-1, 4)
    if len(rows) < 2:
        return None
    b0 = rate / fps
    bb = (b0 * (1 - max_drift_ppm * 1e-6), b0 * (1 + max_drift_ppm * 1e-6))
    kept = np.ones(len(rows), bool)
    fit = _polygon_fit(rows, bb, slack)
    for _ in range(len(rows) // 10 if len(rows) >= 6 else 0):  # up to 10 % of the edges may be outliers
        if fit is None or fit[2] <= miss_tol:
            break
        a, b = fit[0], fit[1]
        vlo, vhi, mlo, mhi = rows.T
        off = np.maximum(np.maximum(a + b * vlo - mhi, mlo - a - b * vhi), 0.0)
        off[~kept] = -np.inf
        kept[int(np.argmax(off))] = False
        fit = _polygon_fit(rows[kept], bb, slack)
    if fit is None:
        return None
    _, b_c, e, pts = fit
    to_ppm = 1e6 / b0
    half = float(np.ptp(pts[:, 1])) / 2 * to_ppm
    touches = bool(pts[:, 1].max() > bb[1] - 1e-9 * b0 or pts[:, 1].min() < bb[0] + 1e-9 * b0)
    a, b, drift, sd = drift_posterior(pts, b0, prior_sd_ppm)
    rng = (float(pts[:, 1].min() / b0 - 1) * 1e6, float(pts[:, 1].max() / b0 - 1) * 1e6)
    return EdgeFit(a, b, e, drift, sd, half, touches, int(kept.sum()), kept, rng, (b_c / b0 - 1) * 1e6)


def fit_offset_edges(rows, b: float) -> tuple[float, float, float, float]:
    """The offset ``a`` at a held rate ``b``: centre of the offsets that put every edge inside its boxes.

    Returns (a, lo, hi, miss): the window [lo, hi] of consistent offsets (mo-cap frames; when the boxes
    disagree, ``lo > hi`` and ``miss`` is half the disagreement).
    """
    vlo, vhi, mlo, mhi = np.asarray(rows, float).reshape(-1, 4).T
    lo, hi = float(np.max(mlo - b * vhi)), float(np.min(mhi - b * vlo))
    return 0.5 * (lo + hi), lo, hi, max(0.0, (lo - hi) / 2)


def edge_rows(video_edges, mocap_edges) -> np.ndarray:
    """(N, 4) boxes of the edges seen by both systems.

    Parameters
    ----------
    video_edges, mocap_edges : (K, 4) float, matched flashes in the same order: (on lo, on hi, off lo,
        off hi), NaN where that edge was not seen (a flash lit at the start or the end).
    """
    v, m = np.asarray(video_edges, float).reshape(-1, 4), np.asarray(mocap_edges, float).reshape(-1, 4)
    on = np.column_stack([v[:, 0], v[:, 1], m[:, 0], m[:, 1]])
    off = np.column_stack([v[:, 2], v[:, 3], m[:, 2], m[:, 3]])
    both = np.vstack([on, off])
    return both[np.isfinite(both).all(axis=1)]


def bound_drift(c, gv, gm, fps, rate, max_drift_ppm):
    """Hold a candidate's drift within the bound: refit the offset alone at the nominal rate
    when the fitted drift is beyond it or the flashes span too short a time to measure it
    to the bound (timing +-1 video frame over the span)."""
    v, m = gv[c["jv"]], gm[c["jm"]]
    span_s = np.ptp(v) / fps if v.size else 0.0
    drift = (c["b"] * fps / rate - 1.0) * 1e6
    resolvable = span_s > 0 and (1.0 / fps) / span_s * 1e6 < max_drift_ppm
    if resolvable and abs(drift) <= max_drift_ppm:
        return c
    b = rate / fps
    lo, hi = np.max(m - 0.5 - b * (v + 0.5)), np.min(m + 0.5 - b * (v - 0.5))  # every flash within its frames
    a = 0.5 * (lo + hi) if lo <= hi else float(np.median(m - b * v))
    return {**c, "a": float(a), "b": float(b), "drift_fixed": True}


def rivals_on_edges(pool, edges, fps, rate):
    """The shift candidates (dicts of :func:`pop3d.calib.ledsync.synchronise`) whose matched flashes'
    edges one line passes through (none when not even the shift matching the most flashes has such a
    line). ``edges`` is (video edges, mo-cap edges, max drift ppm, drift claim ppm) of the grid flashes.

    Onsets timed to a dead-time gap or a mis-assumed exposure leave the point residuals of the true
    shift larger than those of a shift that matches a few flashes; the edge boxes do not."""
    ev, em, max_drift, _ = edges
    misses = []
    for c in pool:
        fit = fit_edges(edge_rows(ev[c["jv_e"]], em[c["jm_e"]]), fps, rate, max_drift, miss_tol=np.inf)
        misses.append(np.inf if fit is None else fit.miss)
    most = max(c["n_pairs"] for c in pool)
    if min(m for c, m in zip(pool, misses) if c["n_pairs"] == most) > EDGE_MISS_FRAMES:
        return []  # the edges do not fit even the fullest match (a wrong exposure?): they cannot judge the shifts
    return [c for c, m in zip(pool, misses) if m <= EDGE_MISS_FRAMES]


def fit_candidate_on_edges(c, edges, fps, rate, warnings):
    """A shift candidate refitted on its matched flashes' edges: (candidate, EdgeFit or None, boxes), its
    line the posterior mean of :func:`fit_edges` (the clocks' prior within the polygon, also when the
    polygon touches the clocks' bound on one side or both); edges left out, and a drift not identified
    (3 x its 1-sigma above ``claim`` ppm), are named in ``warnings``."""
    ev, em, max_drift, claim = edges
    boxes = edge_rows(ev[c["jv_e"]], em[c["jm_e"]])
    fit = fit_edges(boxes, fps, rate, max_drift, miss_tol=EDGE_MISS_FRAMES)
    if fit is None:
        return c, None, boxes
    if not fit.kept.all():
        warnings.append(f"{int((~fit.kept).sum())} of {fit.kept.size} LED edges left out: no line passes through "
                        "them and the others (a bird in the LED box, or an exposure other than the one assumed); "
                        "the drift is not identified")
        boxes = boxes[fit.kept]
    if fit.miss > EDGE_MISS_FRAMES:
        warnings.append(f"no line passes through every LED edge (the farthest is {fit.miss * 1e3 / rate:.1f} ms "
                        "off): a bird in the LED box, or an exposure other than the one assumed; the drift is not "
                        "identified")
    if CLAIM_SIGMAS * fit.drift_sd_ppm > claim:
        how = " (the clocks' bound closes that)" if fit.bounded_by_clocks else ""
        warnings.append(f"the LED edges allow drifts of {fit.drift_range_ppm[0]:+.0f} to "
                        f"{fit.drift_range_ppm[1]:+.0f} ppm{how}: the map uses the drift most likely within that, with "
                        f"what clocks do (0 +- {CLOCK_PRIOR_SD_PPM:g} ppm), {fit.drift_ppm:+.0f} +- "
                        f"{fit.drift_sd_ppm:.0f} ppm (1 sigma; {claim / CLAIM_SIGMAS:.1f} needed to identify it)")
    return {**c, "a": fit.a, "b": fit.b, "drift_fixed": False}, fit, boxes
