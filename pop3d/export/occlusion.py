"""Occlusion of keypoints by other birds, estimated from 3D geometry.

The rule (documented in docs/export.md) has two parts; a keypoint is *occluded*
in a camera if either says so:

1. *Other birds*: every rigid body of every bird is a solid ellipsoid fitted to
   its 3D points in that frame (centre = mean of the points; axes = principal
   directions; semi-axes = ``shrink`` x the largest extent of the points along
   each axis, at least ``min_axis`` mm). The keypoint is hidden when the segment
   from the camera centre to it enters an ellipsoid of another bird (a keypoint
   inside another bird's ellipsoid counts too). With ``shrink`` < 1 only a ray
   through another bird's core counts.
2. *Own body* (back-face test): the keypoints of a rigid body lie on its
   surface, with the outward normal approximated by the direction from the
   centroid of the body's keypoints to the keypoint. The keypoint faces away
   from the camera, and is hidden by its own body, when that normal and the
   direction to the camera make an angle over 90 degrees.

Measured against the rendered ground truth of ``pop3d synth`` (see
docs/export.md) the rule agrees on most backpack keypoints and on fewer head
keypoints (the head is small and the beak protrudes); synthetic sessions use
their ground truth instead.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fit_ellipsoids", "estimate_occlusion"]


def fit_ellipsoids(points, point_body, n_bodies: int, shrink: float = 0.8,
                   min_axis: float = 15.0):
    """Fit one ellipsoid per bird and rigid body to its 3D points.

    Parameters
    ----------
    points : (F, B, P, 3) float64, world mm; NaN = missing.
    point_body : (P,) int, body index of each point.
    n_bodies : int, NB.
    shrink : float
        Semi-axis = shrink x the largest absolute extent along that axis.
    min_axis : float
        Smallest semi-axis in mm.

    Returns
    -------
    centers : (F, B, NB, 3) float64, mm; NaN where a body has < 3 points.
    quad : (F, B, NB, 3, 3) float64, 1/mm^2: the ellipsoid is
        ``(x - c)^T quad (x - c) <= 1``; NaN where undefined.
    """
    F, B = points.shape[:2]
    centers = np.full((F, B, n_bodies, 3), np.nan)
    quad = np.full((F, B, n_bodies, 3, 3), np.nan)
    for nb in range(n_bodies):
        pts = points[:, :, np.asarray(point_body) == nb, :]            # (F, B, Pn, 3)
        ok = ~np.isnan(pts).any(axis=-1)
        n = ok.sum(axis=-1)
        good = n >= 3
        if not good.any():
            continue
        z = np.where(ok[..., None], pts, 0.0)
        c = z.sum(axis=-2) / np.maximum(n, 1)[..., None]
        d = np.where(ok[..., None], pts - c[..., None, :], 0.0)
        cov = np.einsum("fbpi,fbpj->fbij", d, d) / np.maximum(n, 1)[..., None, None]
        _, axes = np.linalg.eigh(cov)                                  # columns = axes
        proj = np.einsum("fbpi,fbij->fbpj", d, axes)
        semi = np.maximum(shrink * np.abs(proj).max(axis=-2), min_axis)   # (F, B, 3)
        q = np.einsum("fbij,fbj,fbkj->fbik", axes, 1.0 / semi**2, axes)
        centers[:, :, nb] = np.where(good[..., None], c, np.nan)
        quad[:, :, nb] = np.where(good[..., None, None], q, np.nan)
    return centers, quad


def estimate_occlusion(cameras, keypoints3d, species, points3d_all=None, shrink: float = 0.8,
                       min_axis: float = 15.0, chunk: int = 256,
                       self_occlusion: bool = True) -> np.ndarray:
    """Which keypoints another bird hides from each camera.

    Parameters
    ----------
    cameras : list of pop3d.camera.Camera, (C,)
    keypoints3d : (F, B, K, 3) float64, world mm; NaN = missing.
    species : pop3d.species.Species
        Gives the body of each point.
    points3d_all : (F, B, P, 3) float64, optional
        All points (markers and keypoints) used to fit the ellipsoids; default the keypoints.
    shrink, min_axis : float
        See :func:`fit_ellipsoids`.
    chunk : int
        Frames per vectorised block (memory bound).
    self_occlusion : bool
        Apply the back-face test of the module docstring too.

    Returns
    -------
    (C, F, B, K) bool: True = occluded.
    """
    kp = np.asarray(keypoints3d, dtype=np.float64)
    F, B, K = kp.shape[:3]
    if points3d_all is not None:
        fit_pts, body = np.asarray(points3d_all, dtype=np.float64), species.point_body
    else:
        fit_pts, body = kp, species.keypoint_body
    centers, quad = fit_ellipsoids(fit_pts, body, len(species.bodies), shrink, min_axis)
    other = ~np.eye(B, dtype=bool)                                     # [b, b'] b' != b
    out = np.zeros((len(cameras), F, B, K), dtype=bool)
    for c, cam in enumerate(cameras):
        o = cam.center
        for s in range(0, F, chunk):
            sl = slice(s, s + chunk)
            out[c, sl] = _segment_hits(o, kp[sl], centers[sl], quad[sl], other)
    if self_occlusion:
        out |= _back_facing(cameras, kp, species.keypoint_body, len(species.bodies))
    return out


def _back_facing(cameras, kp, keypoint_body, n_bodies: int) -> np.ndarray:
    """(C, F, B, K) bool: keypoint normal (from its body's keypoint centroid) faces away."""
    body = np.asarray(keypoint_body)
    cent = np.zeros_like(kp)
    for nb in range(n_bodies):
        sel = body == nb
        with np.errstate(invalid="ignore"):
            cent[:, :, sel] = kp[:, :, sel].mean(axis=2, keepdims=True)
    normal = kp - cent
    out = np.empty((len(cameras),) + kp.shape[:3], dtype=bool)
    for c, cam in enumerate(cameras):
        with np.errstate(invalid="ignore"):
            out[c] = (normal * (cam.center - kp)).sum(axis=-1) < 0      # NaN -> False
    return out


def _segment_hits(o, kp, centers, quad, other) -> np.ndarray:
    """(F, B, K) bool: segment o -> kp[f, b, k] enters an ellipsoid of a bird b' != b."""
    d = kp - o                                                         # (F, B, K, 3)
    w = o - centers                                                    # (F, B', NB, 3)
    A = np.einsum("fbki,fynij,fbkj->fbkyn", d, quad, d)
    Bq = np.einsum("fbki,fynij,fynj->fbkyn", d, quad, w)
    Cq = np.einsum("fyni,fynij,fynj->fyn", w, quad, w)[:, None, None] - 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(-Bq / A, 0.0, 1.0)
        qmin = A * t**2 + 2 * Bq * t + Cq
        hit = qmin < 0                                                 # NaN -> False
    hit &= other[None, :, None, :, None]
    return hit.any(axis=(-1, -2))
