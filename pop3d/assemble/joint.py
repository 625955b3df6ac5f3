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

import numpy as np

from ..errors import EmptyResultError

__all__ = ["flash_window", "move_sync", "observations_of", "refine_all_cameras", "edge_miss_ms", "lag_bounds_ms"]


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
    return CameraObservations(res.a + res.b * f, np.asarray(cols, dtype=np.int64), np.asarray(px).reshape(-1, 2))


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
    clocks can do. A drift is claimed when ``limits.drift_claim_sigmas`` times its 1-sigma (scaled by
    the scatter of the per-second offsets) is within ``limits.drift_claim_ppm``; a camera whose drift
    is not claimed is solved again with the drift held, so that it does not bend its pose and offset.
    Each SyncResult in ``syncs`` is moved to its camera's clock. ``points`` (T, M', 3) world mm, the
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
        at_bound = min(abs(free.drift_ppm - drift_bounds[0]), abs(free.drift_ppm - drift_bounds[1])) < 1e-3
        claimed = bool(np.isfinite(free.drift_sd_ppm) and not at_bound  # a drift at the clocks' bound is no measure
                       and limits.drift_claim_sigmas * free.drift_sd_ppm <= limits.drift_claim_ppm)
        fit = free if claimed else fit_pose_time(free.camera, obs[c], pts, first, rate, bounds)
        _report_fit(fit, free, obs[c], cam.size, reports_sync[c], reports_ext[c], lo_ms, hi_ms)
        if not lo_ms - slack + 1e-3 < fit.lag_ms < hi_ms + slack - 1e-3:
            raise EmptyResultError(f"sync {cam.name}: the markers reproject best at the edge of what the flashes "
                                   f"allow ({lo_ms:+.1f} to {hi_ms:+.1f} ms, +-{slack:g} ms): wrong LED box, "
                                   "whole-period shift or mo-cap file?")
        if not lo_ms <= fit.lag_ms <= hi_ms:
            reports_sync[c].warnings.append(f"the markers reproject best {fit.lag_ms:+.1f} ms from the flash fit, "
                                            f"outside the flashes' window ({lo_ms:+.1f} to {hi_ms:+.1f} ms)")
        _apply_time(r, fit.lag_ms * rate / 1e3, free, claimed, fit.ref_frame if obs[c].mocap_frames.size else r.a,
                    limits, reports_sync[c])
        reports_sync[c].figures["flash_edge_miss_ms"] = edge_miss_ms(r)
        _sync_bound(r, fit, free, claimed, limits, reports_sync[c], cam.name)
        out.append(fit.camera)
    return out


def _sync_bound(res, fit, free, claimed: bool, limits, rep, name: str) -> None:
    """``marker_sync_bound_ms``: how far the map may be off at the farthest flash, ``drift_claim_sigmas``
    times the offset's 1-sigma plus the drift's bound (claimed by the markers: the same sigmas of its
    1-sigma; by the flashes: their half-width; else ``drift_bound_ppm``) over the flash's distance from
    the markers' mean frame; a warning above
    ``limits.sync_warn_ms`` (a camera with few markers found)."""
    k = limits.drift_claim_sigmas
    far_s = float(np.max(np.abs(res.sync.mocap_frames - fit.ref_frame))) / res.rate if res.sync.mocap_frames.size \
        else 0.0
    if claimed:
        drift = k * free.drift_sd_ppm
    elif rep.figures.get("drift_held"):
        drift = rep.figures.get("drift_bound_ppm") or limits.max_drift_ppm
    else:  # claimed by the flashes: every line through the LED edges within their half-width
        drift = rep.figures.get("flash_drift_halfwidth_ppm", limits.max_drift_ppm)
    bound = float(k * fit.lag_sd_ms + drift * 1e-6 * far_s * 1e3)
    rep.figures["marker_sync_bound_ms"] = bound
    if not bound <= limits.sync_warn_ms:
        rep.warnings.append(f"the markers found time {name} only to +-{bound:.1f} ms at the flashes ({k:g} sigma of "
                            f"their offset, +-{fit.lag_sd_ms:.2f} ms, plus the drift's bound +-{drift:.0f} ppm over "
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


def _apply_time(res, shift_frames: float, free, claimed: bool, m_ref: float, limits, rep) -> None:
    """Move the sync ``res`` by the markers' shift at mo-cap frame ``m_ref``; take the drift of the free
    fit ``free`` (PoseTimeFit) when ``claimed``, else keep the rates and say what is bounded: the
    clocks' or the flashes' bound, or, when tighter, the markers' (``drift_claim_sigmas`` of their
    1-sigma, plus how far their estimate is from the rate kept)."""
    drift_ppm, drift_sd = free.drift_ppm, free.drift_sd_ppm
    rep.figures.update(marker_drift_ppm=float(res.drift_ppm + drift_ppm), marker_drift_sd_ppm=float(drift_sd))
    d = drift_ppm * 1e-6 if claimed else 0.0
    # m' = m + shift + d (m - m_ref) with m = a + b v
    a_new = res.a + shift_frames + d * (res.a - m_ref)
    res.b = res.b * (1 + d)
    move_sync(res, a_new)
    rep.figures.update(drift_ppm=float(res.drift_ppm) if claimed or not rep.figures.get("drift_held") else None,
                       offset_s=float(res.offset_s), drift_claimed=claimed)
    if claimed:
        rep.figures["drift_held"] = False
        for k in ("drift_bound_ppm", "sync_bound_ms", "drift_estimate_ppm"):
            rep.figures.pop(k, None)
        # the flashes' "drift not claimed" no longer holds: the markers measured it
        rep.warnings = [w for w in rep.warnings if "too short to measure the clock drift" not in w
                        and "no drift is claimed" not in w and "drift not identified" not in w]
        return
    if not rep.figures.get("drift_held"):
        return
    need = limits.drift_claim_ppm / limits.drift_claim_sigmas
    rep.warnings.append(f"the markers measure the drift to only +-{drift_sd:.0f} ppm (1 sigma; {need:.1f} "
                        "needed): no drift is claimed")
    marker_bound = limits.drift_claim_sigmas * drift_sd + abs(drift_ppm)
    old = rep.figures.get("drift_bound_ppm")
    if np.isfinite(marker_bound) and old is not None and marker_bound < old:
        span = rep.figures["sync_bound_ms"] / old if old else 0.0
        rep.figures.update(drift_bound_ppm=float(marker_bound), sync_bound_ms=float(marker_bound * span),
                           drift_bound_from="markers")
