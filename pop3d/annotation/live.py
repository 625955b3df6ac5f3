"""Live triangulation of the clicks of one frame, for the annotation views.

As soon as a keypoint has clicks in two views, :func:`live_triangulation`
gives its 3D point (:func:`pop3d.pipeline.triangulate.triangulate_points`:
DLT on undistorted points, reprojection refinement with the full distortion
model, outlier views rejected when three or more views see it), its
reprojection into every camera and the residual (px) of every click.
All keypoints of all birds of the frame are solved in one vectorised call.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from pop3d.pipeline.triangulate import Flag, triangulate_points

__all__ = ["LiveResult", "live_triangulation", "update_live", "triangulate_clicks"]


@dataclass(frozen=True)
class LiveResult:
    """Triangulated clicks of one video frame.

    Attributes
    ----------
    frame : int, video frame
    clicks : (C, B, K, 2) float64, px; NaN where not clicked (or not visible)
    points : (B, K, 3) float64, world mm; NaN where fewer than two views (or degenerate)
    reprojected : (C, B, K, 2) float64, px, the 3D point projected into every camera
        (NaN where there is no point or it is behind that camera)
    residual : (C, B, K) float64, px, distance click - reprojection; NaN where not clicked
    used : (C, B, K) bool, clicks used in the solution (False: rejected as an outlier)
    flags : (B, K) int64, :class:`pop3d.pipeline.triangulate.Flag` bits
    """

    frame: int
    clicks: np.ndarray
    points: np.ndarray
    reprojected: np.ndarray
    residual: np.ndarray
    used: np.ndarray
    flags: np.ndarray

    def describe(self, b: int, k: int) -> str:
        """A short status of one keypoint, e.g. ``"3 views, max residual 0.8 px"``."""
        n = int(np.isfinite(self.clicks[:, b, k, 0]).sum())
        if not np.isfinite(self.points[b, k]).all():
            why = Flag.describe(int(self.flags[b, k])) if n >= 2 else "click a second view"
            return f"{n} view{'s' if n != 1 else ''}: {why}"
        r = np.nanmax(np.where(self.used[:, b, k], self.residual[:, b, k], np.nan))
        text = f"{int(self.used[:, b, k].sum())} views, max residual {r:.2f} px"
        if self.flags[b, k] & Flag.VIEW_REJECTED:
            text += " (a view disagrees)"
        return text


def triangulate_clicks(clicks, cameras, outlier_px: float = 10.0):
    """Triangulate (C, ..., 2) clicks; returns (points (..., 3), reprojected (C, ..., 2), residual, used, flags).

    Parameters
    ----------
    clicks : (C, ..., 2) float64, px (OpenCV convention, distorted); NaN = no click
    cameras : sequence of C Camera
    outlier_px : float, reprojection error above which a view is an outlier
    """
    clicks = np.asarray(clicks, np.float64)
    C, shape = clicks.shape[0], clicks.shape[1:-1]
    flat = clicks.reshape(C, -1, 2)
    N = flat.shape[1]
    clicked = np.isfinite(flat).all(-1)
    todo = np.flatnonzero(clicked.sum(0) >= 2)  # the others cannot be triangulated: skip the work
    X = np.full((N, 3), np.nan)
    used = np.zeros((C, N), bool)
    flags = np.full(N, int(Flag.TOO_FEW_VIEWS), np.int64)
    if len(todo):
        with warnings.catch_warnings():  # a camera without any click: the undistortion's nanmax warns
            warnings.filterwarnings("ignore", "All-NaN slice", RuntimeWarning)
            tr = triangulate_points(flat[:, todo], cameras, outlier_px=outlier_px)
        X[todo], used[:, todo], flags[todo] = tr.points, tr.used, tr.flags
    reproj = np.full((C, N, 2), np.nan)
    ok = np.isfinite(X).all(-1)
    for c, cam in enumerate(cameras):
        front = np.zeros(N, bool)
        front[ok] = cam.in_front(X[ok])
        reproj[c, front] = cam.project(X[front])
    res = np.where(clicked, np.linalg.norm(reproj - flat, axis=-1), np.nan)
    return (X.reshape(shape + (3,)), reproj.reshape((C,) + shape + (2,)), res.reshape((C,) + shape),
            (used & ok[None]).reshape((C,) + shape), flags.reshape(shape))


def live_triangulation(store, frame: int, cameras, outlier_px: float = 10.0) -> LiveResult:
    """Triangulate every clicked keypoint of one frame of an annotation store.

    Parameters
    ----------
    store : pop3d.annotation.store.AnnotationStore
    frame : int, video frame
    cameras : sequence of C Camera, in ``store.cameras`` order
    outlier_px : float, see :func:`triangulate_clicks`

    Returns
    -------
    LiveResult
    """
    _, xy, _ = store.arrays([int(frame)])
    clicks = xy[:, 0]  # (C, B, K, 2)
    X, reproj, res, used, flags = triangulate_clicks(clicks, cameras, outlier_px)
    return LiveResult(int(frame), clicks, X, reproj, res, used, flags)


def update_live(prev: LiveResult | None, store, frame: int, cameras, outlier_px: float = 10.0) -> LiveResult:
    """:func:`live_triangulation`, re-solving only the keypoints whose clicks changed since ``prev``.

    A click changes one keypoint, so the GUI re-triangulates one point instead of
    the whole frame; the result equals a full :func:`live_triangulation`.
    """
    if prev is None or prev.frame != int(frame):
        return live_triangulation(store, frame, cameras, outlier_px)
    _, xy, _ = store.arrays([int(frame)])
    clicks = xy[:, 0]
    same = (clicks == prev.clicks) | (np.isnan(clicks) & np.isnan(prev.clicks))
    changed = ~same.all(axis=(0, -1))  # (B, K)
    if not changed.any():
        return prev
    X, reproj, res, used, flags = (a.copy() for a in (prev.points, prev.reprojected, prev.residual, prev.used,
                                                       prev.flags))
    b, k = np.nonzero(changed)
    X[b, k], reproj[:, b, k], res[:, b, k], used[:, b, k], flags[b, k] = triangulate_clicks(
        clicks[:, b, k], cameras, outlier_px)
    return LiveResult(int(frame), clicks, X, reproj, res, used, flags)
