"""Where the marker finder puts a ball's centre against where the mo-cap puts it: one world shift.

A ball lit from above is brighter on top, and its dark lower half is lost against
the floor, so the finder's centre (:mod:`pop3d.assemble.blobs`) sits towards the
lit top in every camera. Each camera's pose then absorbs it (a camera moved by
the opposite shift sees the mo-cap centre where the finder found the ball), and
every camera makes the same mistake: the whole reconstruction is that shift off
the mo-cap's world (measured on ``synth --raw`` sessions: triangulated keypoints
2.0-2.5 mm low in z, the whole 1.3x acceptance at 1920x1080). The markers alone
cannot tell (a shift of the world and of every camera centre look the same), but
the clicks can: a user clicks the ball's centre, not its lit top. With the poses
held by the markers found, the clicks' residuals are linear in the shift, and the
four cameras' different directions pin all three components.

:func:`marker_centre_shift` finds the world shift ``d`` (mm) such that the markers found
in the video are the mo-cap markers moved by ``d`` (Gauss-Newton on the clicks'
residuals, every camera's pose and time offset solved again on its clicks plus
markers at each step), with its 1-sigma from the clicks' scatter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

if TYPE_CHECKING:
    from ..camera import Camera

__all__ = ["CentreShift", "marker_centre_shift", "shifted_observations", "with_shifted_copy"]

#: finite-difference step of the shift, mm
STEP_MM = 1.0
#: clicks whose residual is above this (px) at the start do not count (a swapped or mis-clicked marker)
CLICK_INLIER_PX = 3.0


@dataclass
class CentreShift:
    """``shift_mm`` (3,) world mm: the markers found sit there against the mo-cap's; ``sd_mm`` (3,) its 1-sigma;
    ``n_clicks`` the clicks it rests on; ``click_rms_px`` their RMS before and after."""

    shift_mm: np.ndarray
    sd_mm: np.ndarray
    n_clicks: int
    click_rms_px: tuple


def with_shifted_copy(points, shift_mm) -> np.ndarray:
    """(T, 2M, 3): the (T, M, 3) mo-cap ``points`` (world mm) followed by a copy moved by ``shift_mm`` (3,)."""
    pts = np.asarray(points, float)
    return np.concatenate([pts, pts + np.asarray(shift_mm, float)], axis=1)


def shifted_observations(obs, n_clicks: int, n_markers: int):
    """CameraObservations ``obs`` whose rows after the first ``n_clicks`` (the markers found) point at the
    moved copy of :func:`with_shifted_copy` (column + ``n_markers``)."""
    from ..calib.extrinsics import CameraObservations

    cols = np.asarray(obs.columns, np.int64).copy()
    cols[n_clicks:] += n_markers
    return CameraObservations(obs.mocap_frames, cols, obs.px, obs.groups)


def _click_residuals(cams, obs, n_clicks, points, first: int, rate: float, bounds, shift) -> np.ndarray:
    """(sum n_clicks, 2) px: every camera's clicks against its pose and offset fitted on clicks plus the
    markers found moved by ``shift`` (NaN where a click's marker is not tracked)."""
    from ..calib.extrinsics import _marker_at
    from ..calib.posetime import fit_pose_time

    M = points.shape[1]
    ext = with_shifted_copy(points, shift)
    out = []
    for cam, o, n, b in zip(cams, obs, n_clicks, bounds):
        fit = fit_pose_time(cam, shifted_observations(o, n, M), ext, first, rate, b)
        X = _marker_at(points, first, o.columns[:n], o.mocap_frames[:n] + fit.lag_ms * rate / 1e3)
        posed = cast("Camera", fit.camera)
        out.append(posed.project(X) - o.px[:n] if n else np.empty((0, 2)))
    return np.concatenate(out) if out else np.empty((0, 2))


def marker_centre_shift(cams, obs, n_clicks, points, first: int, rate: float, bounds, iterations: int = 2):
    """The world shift (mm) of the markers found against the mo-cap's, from the clicks (module text).

    Parameters
    ----------
    cams : list of C Camera (first poses); obs : list of C CameraObservations, each camera's
        ``n_clicks[c]`` clicks first, then the markers found in its video.
    points : (T, M, 3) mo-cap world mm (NaN missing), frame ``first`` first, ``rate`` Hz.
    bounds : list of C (lo, hi) ms, where each camera's time offset may move.

    Returns
    -------
    CentreShift, or None with fewer than 12 clicks that fit within :data:`CLICK_INLIER_PX` or no
    markers found.
    """
    pts = np.asarray(points, float)
    if sum(o.px.shape[0] - n for o, n in zip(obs, n_clicks)) == 0:
        return None
    d = np.zeros(3)

    def resid(shift):
        return _click_residuals(cams, obs, n_clicks, pts, first, rate, bounds, shift)

    r0 = resid(d)
    use = np.isfinite(r0).all(1) & (np.linalg.norm(r0, axis=1) < CLICK_INLIER_PX)
    if use.sum() < 12:
        return None
    rms0 = float(np.sqrt(np.mean(r0[use] ** 2)))
    r, J = r0, None
    for _ in range(iterations):
        J = np.stack([((resid(d + STEP_MM * e) - r) / STEP_MM)[use].ravel() for e in np.eye(3)], 1)
        ok = np.isfinite(J).all(1) & np.isfinite(r[use].ravel())
        step, *_ = np.linalg.lstsq(J[ok], -r[use].ravel()[ok], rcond=None)
        d = d + step
        r = resid(d)
    assert J is not None
    ok = np.isfinite(J).all(1) & np.isfinite(r[use].ravel())
    e = r[use].ravel()[ok]
    try:
        cov = np.linalg.inv(J[ok].T @ J[ok]) * float(np.mean(e ** 2))
    except np.linalg.LinAlgError:
        return None
    return CentreShift(d, np.sqrt(np.maximum(np.diag(cov), 0.0)), int(use.sum()),
                       (rms0, float(np.sqrt(np.mean(e ** 2)))))
