"""Annotation arrays: what the reference pipeline publishes, and the truth.

Published (the 3D-POP reference code): per 100 Hz mo-cap frame and rigid body, a
rigid fit (Arun/Kabsch) of the template markers to the measured markers (NaN
when any marker is missing); every point is the template transformed by that
pose; video frame ``f`` takes the mo-cap frame ``round(sync(f))``; 2D is
``cv2.projectPoints`` of float32 3D with distortion, NaN outside [0, W] x [0, H];
boxes follow the published rule (over all points, forward-filled while a marker
is NaN; the pipeline NaNs only ``x > W`` / ``y > H`` before boxing).

Truth: the same layout from the true poses at the true video exposure times,
projected in float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..bbox import published_bbox
from ..species import Species
from .fit import rigid_fit, transform
from .timing import Clocks, reference_mocap_frames

__all__ = ["Annotation", "fit_points", "true_points", "published_annotation", "true_annotation", "project_cv"]


@dataclass
class Annotation:
    """One set of published-layout arrays.

    Attributes
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing.
    points2d : (C, F, B, P, 2) float64, px, NaN = missing or outside the image.
    bbox : (C, F, B, 4) float64, x, y, w, h px.
    """

    points3d: np.ndarray
    points2d: np.ndarray
    bbox: np.ndarray


def fit_points(species: Species, templates, measured) -> np.ndarray:
    """Rigid-fit every body to measured markers and propagate its points.

    Parameters
    ----------
    species : Species
    templates : list of BirdTemplate, (B,)
    measured : (T, B, Mall, 3) float, world mm, NaN = missing.

    Returns
    -------
    (T, B, P, 3) float64, world mm (a body is all NaN when any of its markers is).
    """
    T, B = measured.shape[:2]
    out = np.full((T, B, species.n_points, 3), np.nan)
    start = 0
    for k, body in enumerate(species.bodies):
        nm = len(body.markers)
        idx = species.body_point_index(k)
        for b, tp in enumerate(templates):
            R, t = rigid_fit(tp.markers(k, nm), measured[:, b, start:start + nm])
            out[:, b, idx] = transform(R, t, tp.body_points[k])
        start += nm
    return out


def project_cv(cam, points, float32: bool = True) -> np.ndarray:
    """``cv2.projectPoints`` with distortion, NaN in -> NaN out.

    Parameters
    ----------
    cam : Camera
    points : (..., 3) float, world mm.
    float32 : bool
        Cast to float32 first, as the reference pipeline does.

    Returns
    -------
    (..., 2) float64 px.
    """
    p = np.asarray(points, dtype=np.float64)
    flat = p.reshape(-1, 3)
    ok = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
    out = np.full((flat.shape[0], 2), np.nan)
    # in blocks: cv2 also returns the (2N, 15) Jacobian, 1.5 GB for a 20-min, 10-bird session at once
    for s in range(0, ok.size, PROJECT_BLOCK):
        rows = ok[s:s + PROJECT_BLOCK]
        src = flat[rows].astype(np.float32 if float32 else np.float64)
        px, _ = cv2.projectPoints(src, cam.rvec, cam.tvec, cam.K, cam.dist)
        out[rows] = px.reshape(-1, 2)
    return out.reshape(p.shape[:-1] + (2,))


#: points per ``cv2.projectPoints`` call in :func:`project_cv` (its Jacobian: 240 bytes a point)
PROJECT_BLOCK = 1 << 18


def _annotate(species: Species, points3d, cams, float32: bool) -> Annotation:
    p2, boxes = [], []
    for cam in cams:
        px = project_cv(cam, points3d, float32)
        w, h = cam.size
        with np.errstate(invalid="ignore"):
            beyond = (px[..., 0] > w) | (px[..., 1] > h)
            negative = (px[..., 0] < 0) | (px[..., 1] < 0)
        boxes.append(published_bbox(np.where(beyond[..., None], np.nan, px), species.point_is_marker))
        p2.append(np.where((beyond | negative)[..., None], np.nan, px))
    return Annotation(points3d, np.stack(p2), np.stack(boxes))


def published_annotation(species: Species, templates, measured, clocks: Clocks, cams) -> Annotation:
    """What the reference pipeline would publish from the measured mo-cap.

    Parameters
    ----------
    measured : (T, B, Mall, 3) float, world mm (bird markers of the mo-cap).
    """
    pts100 = fit_points(species, templates, measured)
    rows = reference_mocap_frames(clocks) - clocks.mocap_first_frame
    rows = np.clip(rows, 0, pts100.shape[0] - 1)
    return _annotate(species, pts100[rows], cams, float32=True)


def true_points(templates, poses) -> np.ndarray:
    """(N, B, P, 3) float64 world mm: every template point moved by the true poses.

    Parameters
    ----------
    templates : list of BirdTemplate, (B,)
    poses : (R (N, B, NB, 3, 3), t (N, B, NB, 3))
    """
    R, t = poses
    return np.concatenate([np.stack([transform(R[:, b, k], t[:, b, k], tp.body_points[k])
                                     for b, tp in enumerate(templates)], axis=1)
                           for k in range(R.shape[2])], axis=2)


def true_annotation(species: Species, templates, poses, cams) -> Annotation:
    """The truth in the published layout.

    Parameters
    ----------
    poses : (R (F, B, NB, 3, 3), t (F, B, NB, 3))
        True poses at the video exposure times.
    """
    return _annotate(species, true_points(templates, poses), cams, float32=False)
