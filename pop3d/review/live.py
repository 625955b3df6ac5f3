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

from ..pipeline.triangulate import Flag, triangulate_points

__all__ = ["LiveResult", "live_triangulation", "triangulate_clicks"]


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
            return f"{n} view{'s' if n != 1 else ''}: {Flag.describe(int(self.flags[b, k])) if n >= 2 else 'click a second view'}"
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
    with warnings.catch_warnings():  # a camera without any click: the undistortion's nanmax warns
        warnings.filterwarnings("ignore", "All-NaN slice", RuntimeWarning)
        tr = triangulate_points(clicks.reshape(C, -1, 2), cameras, outlier_px=outlier_px)
    X = tr.points
    reproj = np.full((C, len(X), 2), np.nan)
    ok = np.isfinite(X).all(-1)
    for c, cam in enumerate(cameras):
        front = np.zeros(len(X), bool)
        front[ok] = cam.in_front(X[ok])
        reproj[c, front] = cam.project(X[front])
    clicked = np.isfinite(clicks.reshape(C, -1, 2)).all(-1)
    res = np.where(clicked, np.linalg.norm(reproj - clicks.reshape(C, -1, 2), axis=-1), np.nan)
    return (X.reshape(shape + (3,)), reproj.reshape((C,) + shape + (2,)), res.reshape((C,) + shape),
            (tr.used & ok[None]).reshape((C,) + shape), tr.flags.reshape(shape))


def live_triangulation(store, frame: int, cameras, outlier_px: float = 10.0) -> LiveResult:
    """Triangulate every clicked keypoint of one frame of an annotation store.

    Parameters
    ----------
    store : pop3d.pipeline.annotations.AnnotationStore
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
