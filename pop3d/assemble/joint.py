"""Every camera's pose and time offset refined together on every mo-cap marker it sees.

The observations of a camera are its clicks and the markers found in its video
(:mod:`pop3d.assemble.blobs`), of every bird, over the whole recording. Their
3D positions come from the mo-cap (the world is held by it), so
:func:`pop3d.calib.extrinsics.refine_poses_and_offsets` adjusts, for all cameras
in one bundle adjustment, the six pose parameters and the time offset of each,
the offset bounded by the window its flashes allow (:func:`flash_window`), and the
drift. The
offset at which the markers reproject best is then the check of the flash sync:
it is bounded by the flashes, and a camera whose markers pull hard against the
bound is reported.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import EmptyResultError

__all__ = ["CLICKS_CHI2_LIMIT", "CLICKS_MISFIT_PER_CLICK", "clicks_misfit", "markers_disagree", "flash_window",
           "move_sync", "observations_of", "precision_groups", "refine_all_cameras", "edge_miss_ms", "lag_bounds_ms"]


#: how much worse (a chi-square) the clicks may fit the pose refined on the markers found than their own pose
#: before the markers are taken to disagree with them: the 0.1 % level of chi-square with 6 degrees of freedom
#: (the pose's parameters; ``scipy.stats.chi2.ppf(0.999, 6)``) ...
CLICKS_CHI2_LIMIT = 22.46
#: ... and, per click, more than this (in the clicks' variance): the refined pose moves them, on average, by
#: more than their own scatter. A single world shift of the markers found leaves each camera's pose a little
#: off the clicks (at 3840x2160 seen as chi-squares of 5-23 over 30 clicks, 0.3-0.9 per click, on poses within
#: 0.7 mm); markers taken for the bird's own edges gave 220 over 30 (7.3 per click) on a pose 73 mm off.
CLICKS_MISFIT_PER_CLICK = 1.0


def markers_disagree(chi2: float, n_clicks: int) -> bool:
    """Whether the clicks' :func:`clicks_misfit` ``chi2`` over ``n_clicks`` says the markers' pose is wrong:
    significant (:data:`CLICKS_CHI2_LIMIT`) and material (:data:`CLICKS_MISFIT_PER_CLICK`)."""
    return chi2 > CLICKS_CHI2_LIMIT and chi2 > CLICKS_MISFIT_PER_CLICK * n_clicks


def clicks_misfit(own_px, refined_px, n_params: int = 6) -> tuple[float, int]:
    """How much worse the clicks fit a refined pose than the pose fitted on them alone, as a chi-square.

    Parameters
    ----------
    own_px, refined_px : (N,) float64 px, each click's reprojection error under its own pose and under the
        refined one (NaN: not compared).
    n_params : int, the parameters the clicks' own pose was fitted with.

    Returns
    -------
    chi2 : float, ``(S - S0) / s^2``, ``S0`` and ``S`` the clicks' sums of squared errors under both poses
        and ``s^2 = S0 / (2n - n_params)`` their scatter per axis, over the ``n`` clicks within 4 sigma of
        their own pose (sigma from the median error: a mis-clicked marker neither dominates nor hides the
        difference). When both poses are right it is about chi-square with ``n_params`` degrees of freedom;
        0 when the clicks are too few to say.
    n : int, the clicks compared.
    """
    e0, e = np.asarray(own_px, float), np.asarray(refined_px, float)
    ok = np.isfinite(e0) & np.isfinite(e)
    if ok.any():
        sigma = float(np.median(e0[ok])) / np.sqrt(2 * np.log(2))  # median of a 2D error of sigma per axis
        ok &= e0 <= 4 * sigma
    n = int(ok.sum())
    dof = 2 * n - n_params
    if dof < 1:
        return 0.0, n
    s0 = float(np.sum(e0[ok] ** 2))
    if s0 <= 0.0:
        return (0.0 if float(np.sum(e[ok] ** 2)) <= 0.0 else float("inf")), n
    return float((np.sum(e[ok] ** 2) - s0) / (s0 / dof)), n


def flash_window(res) -> tuple[float, float]:
    """Offsets ``a`` (mo-cap frames at video frame 0, drift as fitted) that put every matched flash
    inside its video frame and its mo-cap frame (onsets known to +-half a frame in each), or, when
    the sync was fitted on the LED edges, inside their boxes (:meth:`SyncResult.edge_window`)."""
    window = res.edge_window() if hasattr(res, "edge_window") else None
    if window is not None:
        return window
    v, m = res.pairs[:, 0], res.pairs[:, 1]
    lo = np.max(m - 0.5 - res.b * (v + 0.5))
    hi = np.min(m + 0.5 - res.b * (v - 0.5))
    return float(lo), float(hi)


def move_sync(res, a: float) -> None:
    """Set the offset of a SyncResult (mo-cap frame at video frame 0) and its flash table."""
    from ..sync import SyncMap

    res.a = float(a)
    res.sync = SyncMap(res.sync.video_frames, res.a + res.b * res.sync.video_frames.astype(np.float64))


def observations_of(mi, clicks, blobs, res):
    """CameraObservations of one camera: its clicks (frame, subject, marker, x, y) and its ``blobs``
    (MarkerBlobs or None), at the mo-cap frames of the sync ``res`` (lag 0)."""
    from ..calib.extrinsics import CameraObservations

    a = mi.assignment
    frames = [int(c[0]) for c in clicks]
    cols = [int(a.index[a.birds.index(c[1]), a.markers.index(c[2])]) for c in clicks]
    px = [[float(c[3]), float(c[4])] for c in clicks]
    if blobs is not None and blobs.frames.size:
        frames += blobs.frames.tolist()
        cols += blobs.columns.tolist()
        px += blobs.px.tolist()
    f = np.asarray(frames, dtype=np.float64)
    radius = blobs.radius_px if blobs is not None and blobs.radius_px.size == blobs.frames.size else \
        np.full(f.size - len(clicks), np.nan)
    return CameraObservations(res.a + res.b * f, np.asarray(cols, dtype=np.int64), np.asarray(px).reshape(-1, 2),
                              precision_groups(len(clicks), radius))


def precision_groups(n_clicks: int, radius_px) -> np.ndarray:
    """(n_clicks + N,) int: 0 for the clicks, then each marker found by its ball's expected radius ``radius_px``
    (N,) px, a group per quarter octave (a smaller ball is found less precisely: at 1280x720 the median error
    of balls under 0.8 px across was 1.5-2 times that of balls of 1.2-2 px); NaN radii in group 1."""
    r = np.asarray(radius_px, float)
    k = np.where(np.isfinite(r) & (r > 0), np.floor(4 * np.log2(np.where(r > 0, r, 1.0) / 0.25)), 0)
    return np.r_[np.zeros(n_clicks, np.int64), 1 + np.clip(k, 0, 40).astype(np.int64)]


def window_ms(res, rate: float) -> tuple[float, float]:
    """(lo, hi) ms: the SyncResult's :func:`flash_window` as time offsets from its map (``rate`` Hz mo-cap)."""
    lo, hi = flash_window(res)
    return (lo - res.a) / rate * 1e3, (hi - res.a) / rate * 1e3


def lag_bounds_ms(syncs, rate: float, slack_ms: float) -> list:
    """Per SyncResult, (lo, hi) ms where its time offset may move: its :func:`window_ms` widened by ``slack_ms``."""
    return [(lo - slack_ms, hi + slack_ms) for lo, hi in (window_ms(r, rate) for r in syncs)]


def refine_all_cameras(cams, mi, syncs, obs, limits, reports_sync, reports_ext, points=None):
    """Every camera's pose, time offset and drift refined on its observations ``obs``.

    Nothing is shared between cameras (the mo-cap holds the world, each camera has its own clock),
    so each is solved on its own (:func:`pop3d.calib.posetime.fit_pose_time`). The offsets move
    within each camera's flash window widened by ``limits.lag_agree_ms``; the drift within what
    clocks can do. The markers' drift (its 1-sigma scaled by the scatter of the per-second offsets) is
    combined with the flashes' (their edges with the clocks' prior, :func:`_marker_drift`); when that
    differs from the markers' own, the camera is solved again with the drift held there, so that the
    drift the markers do not measure does not bend its pose and offset. Each SyncResult in ``syncs`` is
    moved to its camera's clock. ``points`` (T, M', 3) world mm, the
    mo-cap markers the observations' columns index (default ``mi.mocap.points``; with the markers found
    moved by :func:`pop3d.assemble.centreshift.with_shifted_copy`). Returns the refined cameras.

    Raises
    ------
    EmptyResultError
        A camera whose markers reproject best at the edge of what its flashes allow by more than
        ``limits.lag_agree_ms`` (wrong LED box, whole-period shift, or mo-cap file).
    """
    from ..calib.posetime import fit_pose_time

    rate, first = mi.mocap.rate, mi.mocap.first_frame
    pts = mi.mocap.points if points is None else points
    slack = limits.lag_agree_ms
    out = []
    for c, (cam, r) in enumerate(zip(cams, syncs)):
        lo_ms, hi_ms = window_ms(r, rate)
        bounds = (lo_ms - slack, hi_ms + slack)
        drift_bounds = (-limits.max_drift_ppm - r.drift_ppm, limits.max_drift_ppm - r.drift_ppm)
        free = fit_pose_time(cam, obs[c], pts, first, rate, bounds, drift_bounds)
        d, sd = _marker_drift(free, r, drift_bounds)
        fit = free
        if not (np.isfinite(free.drift_sd_ppm) and abs(d - free.drift_ppm) <= 0.1 * free.drift_sd_ppm):
            ref = free.ref_frame
            held = replace(obs[c], mocap_frames=obs[c].mocap_frames + d * 1e-6 * (obs[c].mocap_frames - ref))
            fit = fit_pose_time(free.camera, held, pts, first, rate, bounds)
            fit.ref_frame = ref
        _report_fit(fit, free, obs[c], cam.size, reports_sync[c], reports_ext[c], lo_ms, hi_ms)
        if not lo_ms - slack + 1e-3 < fit.lag_ms < hi_ms + slack - 1e-3:
            raise EmptyResultError(f"sync {cam.name}: the markers reproject best at the edge of what the flashes "
                                   f"allow ({lo_ms:+.1f} to {hi_ms:+.1f} ms, +-{slack:g} ms): wrong LED box, "
                                   "whole-period shift or mo-cap file?")
        if not lo_ms <= fit.lag_ms <= hi_ms:
            reports_sync[c].warnings.append(f"the markers reproject best {fit.lag_ms:+.1f} ms from the flash fit, "
                                            f"outside the flashes' window ({lo_ms:+.1f} to {hi_ms:+.1f} ms)")
        _apply_time(r, fit.lag_ms * rate / 1e3, free, d, sd, fit.ref_frame if obs[c].mocap_frames.size else r.a,
                    limits, reports_sync[c])
        reports_sync[c].figures["flash_edge_miss_ms"] = edge_miss_ms(r)
        _sync_bound(r, fit, sd, limits, reports_sync[c], cam.name)
        out.append(fit.camera)
    return out


def _marker_drift(free, res, drift_bounds) -> tuple[float, float]:
    """(drift, 1-sigma) ppm relative to the sync ``res``'s: the markers' (the free PoseTimeFit ``free``; none
    when it ends at the clocks' ``drift_bounds``) combined with the flashes' (0 relative, their 1-sigma
    with the clocks' prior, :attr:`SyncResult.drift_sd_ppm`), clipped to the drifts the LED edges allow."""
    from ..calib.syncfit import combine_drift

    at_bound = min(abs(free.drift_ppm - drift_bounds[0]), abs(free.drift_ppm - drift_bounds[1])) < 1e-3
    meas_sd = np.inf if at_bound else free.drift_sd_ppm  # a drift at the clocks' bound is no measure
    d, sd = combine_drift(free.drift_ppm, meas_sd, 0.0, res.drift_sd_ppm)
    if res.edge_fit is not None:
        lo, hi = (x - res.drift_ppm for x in res.edge_fit.drift_range_ppm)
        d = float(np.clip(d, lo, hi))
    return float(np.clip(d, *drift_bounds)), sd


def _sync_bound(res, fit, drift_sd: float, limits, rep, name: str) -> None:
    """``marker_sync_bound_ms``: how far the map may be off at the farthest flash, ``drift_claim_sigmas``
    times the offset's 1-sigma plus as many of the drift's (``drift_sd`` ppm, markers and flashes
    combined) over the flash's distance from the markers' mean frame; a warning above
    ``limits.sync_warn_ms`` (a camera with few markers found)."""
    k = limits.drift_claim_sigmas
    far_s = float(np.max(np.abs(res.sync.mocap_frames - fit.ref_frame))) / res.rate if res.sync.mocap_frames.size \
        else 0.0
    drift = k * drift_sd
    bound = float(k * fit.lag_sd_ms + drift * 1e-6 * far_s * 1e3)
    rep.figures["marker_sync_bound_ms"] = bound
    if not bound <= limits.sync_warn_ms:
        rep.warnings.append(f"the markers found time {name} only to +-{bound:.1f} ms at the flashes ({k:g} sigma of "
                            f"their offset, +-{fit.lag_sd_ms:.2f} ms, plus the drift's +-{drift:.0f} ppm over "
                            f"{far_s:.1f} s): more markers (clicks) or a longer recording would time it better")


def edge_miss_ms(res) -> float | None:
    """How far (ms, 0 when through every one) the map ``res`` passes from the farthest of the LED edges'
    boxes it was fitted on (a switch-on or -off inside its video frames and mo-cap rows): the flash
    residual of the final map; None without edges."""
    if not len(res.edge_boxes):
        return None
    vlo, vhi, mlo, mhi = np.asarray(res.edge_boxes, float).reshape(-1, 4).T
    lo, hi = mlo - res.b * vhi, mhi - res.b * vlo  # offsets that put each edge in its box
    miss = np.maximum(np.maximum(lo - res.a, res.a - hi), 0.0)
    return float(np.max(miss) / res.rate * 1e3)


def _report_fit(fit, free, o, size, rep_sync, rep_ext, lo_ms: float, hi_ms: float) -> None:
    """The fit's figures: the markers' offset and its 1-sigma (ms), the flash window, and the pose's."""
    from ..calib.extrinsics import image_coverage

    e = fit.errors_px
    inl = np.isfinite(e) & (e < 2.0)
    rep_sync.figures.update(marker_lag_ms=float(fit.lag_ms), marker_lag_sd_ms=float(fit.lag_sd_ms),
                            flash_window_ms=[lo_ms, hi_ms], marker_sigma_inflation=float(free.inflation))
    rep_ext.figures.update(
        n_observations=int(e.size), n_inliers=int(inl.sum()),
        rms_px=float(np.sqrt(np.mean(e[inl] ** 2))) if inl.any() else float("nan"),
        image_coverage=image_coverage(o.px[inl], size), centre_sd_mm=float(fit.centre_sd_mm),
        centre_mm=[round(float(v), 2) for v in fit.camera.center])


def _apply_time(res, shift_frames: float, free, d_ppm: float, sd_ppm: float, m_ref: float, limits, rep) -> None:
    """Move the sync ``res`` by the markers' shift at mo-cap frame ``m_ref`` and by the drift ``d_ppm``
    (relative to its own, 1-sigma ``sd_ppm``: the markers' and the flashes' combined, see
    :func:`_marker_drift`); the report gives the drift, its 1-sigma and whether it is identified
    (``drift_claim_sigmas`` x the 1-sigma within ``drift_claim_ppm``), and the markers' own figures."""
    rep.figures.update(marker_drift_ppm=float(res.drift_ppm + free.drift_ppm),
                       marker_drift_sd_ppm=float(free.drift_sd_ppm))
    d = d_ppm * 1e-6
    # m' = m + shift + d (m - m_ref) with m = a + b v
    a_new = res.a + shift_frames + d * (res.a - m_ref)
    res.b = res.b * (1 + d)
    move_sync(res, a_new)
    bound = limits.drift_claim_sigmas * sd_ppm
    ok = bool(np.isfinite(sd_ppm) and bound <= limits.drift_claim_ppm)
    span = rep.figures["sync_bound_ms"] / rep.figures["drift_bound_ppm"] if rep.figures.get("drift_bound_ppm") else 0.0
    rep.figures.update(drift_ppm=float(res.drift_ppm), drift_sd_ppm=float(sd_ppm), drift_identified=ok,
                       drift_bound_ppm=float(bound), sync_bound_ms=float(bound * span),
                       drift_from="flashes and markers", offset_s=float(res.offset_s))
    rep.warnings = [w for w in rep.warnings if "drift not identified" not in w]
    if not ok:
        need = limits.drift_claim_ppm / limits.drift_claim_sigmas
        rep.warnings.append(f"drift not identified: the markers and the flashes measure it to {res.drift_ppm:+.0f} "
                            f"+- {sd_ppm:.0f} ppm (1 sigma; {need:.1f} needed; the markers alone +-"
                            f"{free.drift_sd_ppm:.0f})")
