"""Non-periodic checks of a video <-> mo-cap sync: project mo-cap markers into the video.

A flash train fixes the sync only up to whole flash periods, and the mo-cap
sees each flash only to the nearest frame. Markers seen in the video (clicked
or detected) settle both: :func:`reprojection_scorer` projects the mo-cap
markers at the video frames through a candidate sync and measures how far
they land from where they were seen; :func:`best_lag` scans small lags.
"""

from __future__ import annotations

import numpy as np

__all__ = ["reprojection_scorer", "interpolate_points", "best_lag"]


def reprojection_scorer(camera, mocap_points, mocap_frames, video_frames, observed_px):
    """A scorer that projects mo-cap markers into the video and compares them to observations.

    Parameters
    ----------
    camera : pop3d.camera.Camera
    mocap_points : (T, M, 3) float64 world mm, NaN = missing.
    mocap_frames : (T,) int, consecutive file frame numbers.
    video_frames : (N,) int, video frames where markers were observed.
    observed_px : (N, M, 2) float64 px, NaN where not observed.

    Returns
    -------
    callable ``scorer(video_to_mocap) -> float``: median pixel distance (inf if nothing compares).
    """
    pts = np.asarray(mocap_points, float)
    first = int(np.asarray(mocap_frames)[0])
    obs = np.asarray(observed_px, float)
    vf = np.asarray(video_frames, float)

    def score(video_to_mocap) -> float:
        proj = camera.project(interpolate_points(pts, first, video_to_mocap(vf)))
        err = np.linalg.norm(proj - obs, axis=-1)
        err = err[np.isfinite(err)]
        return float(np.median(err)) if err.size else np.inf

    return score


def interpolate_points(points, first_frame: int, frames) -> np.ndarray:
    """Linear interpolation of (T, M, 3) trajectories at fractional frame numbers -> (N, M, 3); NaN outside."""
    f = np.asarray(frames, float) - first_frame
    t = points.shape[0]
    ok = np.isfinite(f) & (f >= 0) & (f <= t - 1)
    i0 = np.clip(np.floor(np.where(ok, f, 0)).astype(int), 0, max(t - 2, 0))
    w = (np.where(ok, f, 0) - i0)[:, None, None]
    out = points[i0] * (1 - w) + points[np.minimum(i0 + 1, t - 1)] * w
    out[~ok] = np.nan
    return out


def best_lag(scorer, video_to_mocap, lags_ms, rate: float):
    """Score the sync shifted by each lag; the lag with the lowest score says how far off it is.

    Parameters
    ----------
    scorer : callable from :func:`reprojection_scorer`.
    video_to_mocap : callable, (N,) video frames -> (N,) mo-cap frames.
    lags_ms : (L,) float, lags to try, ms (positive = mo-cap later).
    rate : float, mo-cap rate, Hz.

    Returns
    -------
    best : float, ms
    scores : (L,) float64
    """
    lags = np.asarray(lags_ms, float)
    scores = np.array([scorer(lambda f, d=d: video_to_mocap(f) + d * rate / 1e3) for d in lags])
    return float(lags[int(np.argmin(scores))]), scores
