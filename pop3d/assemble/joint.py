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

__all__ = ["flash_window", "move_sync", "observations_of", "refine_all_cameras"]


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


def refine_all_cameras(cams, mi, syncs, obs, limits, reports_sync, reports_ext):
    """Bundle adjustment of all cameras (pose + time offset) on their observations ``obs``.

    The offsets move within each camera's flash window widened by ``limits.lag_agree_ms``;
    each SyncResult in ``syncs`` is moved to its camera's offset. Returns the refined cameras.

    Raises
    ------
    EmptyResultError
        A camera whose markers reproject best at the edge of what its flashes allow by more than
        ``limits.lag_agree_ms`` (wrong LED box, whole-period shift, or mo-cap file).
    """
    from ..calib.extrinsics import image_coverage, refine_poses_and_offsets

    rate = mi.mocap.rate
    windows = [flash_window(r) for r in syncs]
    slack = limits.lag_agree_ms
    bounds = [((lo - r.a) / rate * 1e3 - slack, (hi - r.a) / rate * 1e3 + slack) for r, (lo, hi) in
              zip(syncs, windows)]
    drift_bounds = [(-limits.max_drift_ppm - r.drift_ppm, limits.max_drift_ppm - r.drift_ppm) for r in syncs]
    _, _, _, (fitted, drift_sd, _) = refine_poses_and_offsets(
        cams, obs, mi.mocap.points, mi.mocap.first_frame, rate, bounds, drift_bounds_ppm=drift_bounds)
    # a drift that is not claimed must not bend the poses and offsets: solve again with every drift
    # held (the claimed ones at their value, the others at the flash fit's)
    claimed = np.isfinite(drift_sd) & (drift_sd <= limits.drift_claim_sd_ppm)
    held = [(d - 1e-3, d + 1e-3) for d in np.where(claimed, fitted, 0.0)]
    out, lags, errs, (_, _, centre_sd) = refine_poses_and_offsets(
        cams, obs, mi.mocap.points, mi.mocap.first_frame, rate, bounds, drift_bounds_ppm=held)
    for c, (cam, r, (lo, hi)) in enumerate(zip(out, syncs, windows)):
        lo_ms, hi_ms = (lo - r.a) / rate * 1e3, (hi - r.a) / rate * 1e3
        e = errs[c]
        inl = np.isfinite(e) & (e < 2.0)
        reports_sync[c].figures.update(marker_lag_ms=float(lags[c]), flash_window_ms=[lo_ms, hi_ms])
        reports_ext[c].figures.update(
            n_observations=int(e.size), n_inliers=int(inl.sum()),
            rms_px=float(np.sqrt(np.mean(e[inl] ** 2))) if inl.any() else float("nan"),
            image_coverage=image_coverage(obs[c].px[inl], cam.size), centre_sd_mm=float(centre_sd[c]),
            centre_mm=[round(float(v), 2) for v in cam.center])
        if not lo_ms - slack + 1e-3 < lags[c] < hi_ms + slack - 1e-3:
            raise EmptyResultError(f"sync {cam.name}: the markers reproject best at the edge of what the flashes "
                                   f"allow ({lo_ms:+.1f} to {hi_ms:+.1f} ms, +-{slack:g} ms): wrong LED box, "
                                   "whole-period shift or mo-cap file?")
        if not lo_ms <= lags[c] <= hi_ms:
            reports_sync[c].warnings.append(f"the markers reproject best {lags[c]:+.1f} ms from the flash fit, "
                                            f"outside the flashes' window ({lo_ms:+.1f} to {hi_ms:+.1f} ms)")
        m_ref = float(np.mean(obs[c].mocap_frames)) if obs[c].mocap_frames.size else r.a
        _apply_time(r, lags[c] * rate / 1e3, fitted[c], drift_sd[c], m_ref, limits, reports_sync[c])
    return out


def _apply_time(res, shift_frames: float, drift_ppm: float, drift_sd: float, m_ref: float, limits, rep) -> None:
    """Move the sync ``res`` by the markers' shift at mo-cap frame ``m_ref``; take their drift only when
    it is measured to ``limits.drift_claim_sd_ppm`` (1 sigma), else keep the rates and say what is bounded."""
    rep.figures.update(marker_drift_ppm=float(drift_ppm), marker_drift_sd_ppm=float(drift_sd))
    claimed = bool(np.isfinite(drift_sd) and drift_sd <= limits.drift_claim_sd_ppm)
    d = drift_ppm * 1e-6 if claimed else 0.0
    # m' = m + shift + d (m - m_ref) with m = a + b v
    a_new = res.a + shift_frames + d * (res.a - m_ref)
    res.b = res.b * (1 + d)
    move_sync(res, a_new)
    rep.figures.update(drift_ppm=float(res.drift_ppm) if claimed or not rep.figures.get("drift_held") else None,
                       offset_s=float(res.offset_s), drift_claimed=claimed)
    if claimed:
        rep.figures["drift_held"] = False
        rep.figures.pop("drift_bound_ppm", None)
        rep.figures.pop("sync_bound_ms", None)
        rep.warnings = [w for w in rep.warnings if "too short to measure the clock drift" not in w]
    elif rep.figures.get("drift_held"):
        rep.warnings.append(f"the markers measure the drift to only +-{drift_sd:.0f} ppm (1 sigma; "
                            f"{limits.drift_claim_sd_ppm:g} needed): no drift is claimed")
