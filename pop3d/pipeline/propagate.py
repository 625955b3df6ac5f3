"""Propagation: body-frame points x per-frame poses -> 3D, 2D, visibility and boxes.

Everything is vectorised over frames, birds and points; frames are processed in
blocks of ``chunk`` so the temporaries stay in cache (no per-frame Python loop).

* 3D: ``X = R_f p + t_f`` per rigid body (markers from ``<bird>.mp``, keypoints
  from the keypoint template), world mm, in the published point order.
* 2D: OpenCV's projection with distortion in numpy (:mod:`pop3d.lens`), equal to
  ``cv2.projectPoints`` to ~1e-9 px; skew kept.
* visibility: in front of the camera (depth > ``min_depth`` mm) and inside the
  image by the published rule ``0 <= x <= W, 0 <= y <= H`` (``Camera.in_image``).
  The published 2D has NaN where a point is not visible.
* boxes: the published rule (``pop3d.bbox``): over all points of a bird, before
  the in-image test, margin 60 px (top 40), top-left clamped at 0, forward-filled
  while any marker is missing; ``clamp=True`` also clamps right/bottom to the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bbox import forward_fill, rule_boxes
from ..errors import Pop3dError
from ..lens import lens_of, project_xy
from .poses import template_markers

__all__ = ["Propagation", "body_points", "world_points", "project_all", "propagate"]


@dataclass
class Propagation:
    """Propagated annotation of F video frames.

    Attributes
    ----------
    birds : list of str, (B,)
    point_names : list of str, (P,) published order
    frames : (F,) int64, video frame indices
    points3d : (F, B, P, 3) float64, world mm, NaN = no pose
    points2d : (C, F, B, P, 2) float64, px; NaN = no pose or not visible
    visible : (C, F, B, P) bool, in front of the camera and inside the image
    bbox : (C, F, B, 4) float64, x, y, w, h px (published rule)
    """

    birds: list
    point_names: list
    frames: np.ndarray
    points3d: np.ndarray
    points2d: np.ndarray
    visible: np.ndarray
    bbox: np.ndarray


def body_points(species, birds, marker_templates: dict, keypoint_templates: dict) -> np.ndarray:
    """Body-frame coordinates of every point of every bird, published order.

    Parameters
    ----------
    species : pop3d.species.Species
    birds : list of str, (B,)
    marker_templates : dict, bird -> {marker name: (3,) body mm} (``<bird>.mp``)
    keypoint_templates : dict, bird -> {keypoint name (``hd_beak`` or ``<bird>_hd_beak``): (3,) body mm}

    Returns
    -------
    (B, P, 3) float64, mm in the frame of each point's rigid body; NaN for keypoints
    missing from a template (they propagate as NaN).
    """
    names = species.point_names
    out = np.full((len(birds), len(names), 3), np.nan)
    for bi, bird in enumerate(birds):
        if bird not in marker_templates:
            raise Pop3dError(f"no marker template (<bird>.mp) for bird {bird}")
        for body in species.bodies:
            idx = species.body_marker_index(body.prefix)
            out[bi, idx] = template_markers(marker_templates[bird], bird, body.markers)
        kt = keypoint_templates.get(bird, {})
        for k, name in zip(species.keypoint_point_index, species.keypoint_names):
            for key in (name, f"{bird}_{name}"):
                if key in kt:
                    out[bi, k] = np.asarray(kt[key], dtype=np.float64).reshape(3)
                    break
    return out


def world_points(R, t, body_pts, point_body) -> np.ndarray:
    """3D of every point: ``R[f, b, body(p)] @ body_pts[b, p] + t[f, b, body(p)]``.

    Parameters
    ----------
    R : (F, B, NB, 3, 3) float64, body -> world
    t : (F, B, NB, 3) float64, world mm
    body_pts : (B, P, 3) float64, body mm
    point_body : (P,) int, rigid body of each point

    Returns
    -------
    (F, B, P, 3) float64, world mm (NaN where the pose is NaN)
    """
    F, B = R.shape[:2]
    P = body_pts.shape[1]
    out = np.empty((F, B, P, 3))
    for k in range(R.shape[2]):
        idx = np.flatnonzero(np.asarray(point_body) == k)
        if len(idx) == 0:
            continue
        contiguous = idx[-1] - idx[0] + 1 == len(idx)
        sel = slice(idx[0], idx[-1] + 1) if contiguous else idx
        X = np.matmul(body_pts[None, :, sel], R[:, :, k].transpose(0, 1, 3, 2))  # (F, B, Pk, 3)
        X += t[:, :, k, None, :]
        out[:, :, sel] = X
    return out


def project_all(points3d, cameras, marker_mask, clamp: bool = False, offset: float = 60.0,
                top: float | None = None, min_depth: float = 1.0, chunk: int = 512, dtype=np.float64):
    """2D, visibility and published-rule boxes in every camera.

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm
    cameras : list of C :class:`pop3d.camera.Camera`
    marker_mask : (P,) bool, points that are markers
    clamp : bool, also clamp the boxes' right/bottom edges to the image
    offset, top : float, box margins in px (60 and 40 in the reference)
    min_depth : float, mm in front of the camera to count as visible
    chunk : int, frames per block
    dtype : numpy dtype of the 2D output (float32 halves memory, < 1e-3 px error)

    Returns
    -------
    points2d : (C, F, B, P, 2) px, NaN where not visible
    visible : (C, F, B, P) bool
    bbox : (C, F, B, 4) float64, x, y, w, h px
    """
    F, B, P, _ = points3d.shape
    C = len(cameras)
    top = offset - round(offset / 3) if top is None else top
    marker_mask = np.asarray(marker_mask, bool)
    out = np.empty((C, F, B, P, 2), dtype=dtype)
    vis = np.empty((C, F, B, P), dtype=bool)
    box = np.empty((C, F, B, 4))
    valid = np.empty((C, F, B), dtype=bool)
    body_ok = np.isfinite(points3d[:, :, marker_mask, 0]).all(-1)  # (F, B)
    midx = np.flatnonzero(marker_mask)

    def one(ci: int) -> None:  # fills camera ci's rows only
        lens = lens_of(cameras[ci])
        W, H = lens.size
        for s in range(0, F, chunk):
            e = min(F, s + chunk)
            u, v, z = project_xy(lens, points3d[s:e])
            front = z > min_depth
            ok = body_ok[s:e] & front[..., midx].all(-1)
            u[~front] = np.nan
            box[ci, s:e] = rule_boxes(u, v, ok, offset, top, (W, H) if clamp else None)
            valid[ci, s:e] = ok
            vis_b = front & (u >= 0) & (u <= W) & (v >= 0) & (v <= H)
            o = out[ci, s:e]
            o[..., 0] = np.where(vis_b, u, np.nan)
            o[..., 1] = np.where(vis_b, v, np.nan)
            vis[ci, s:e] = vis_b
        box[ci] = forward_fill(box[ci], valid[ci], axis=0)

    if C > 1 and F > chunk:  # the cameras on two threads (numpy's passes release the GIL)
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(2) as pool:
            list(pool.map(one, range(C)))
    else:
        for ci in range(C):
            one(ci)
    return out, vis, box


def propagate(poses, body_pts, species, cameras, clamp: bool = False, chunk: int = 512,
              dtype=np.float64) -> Propagation:
    """Propagate templates to every video frame and camera.

    Parameters
    ----------
    poses : pop3d.pipeline.poses.PoseSeries
        Poses at video frames (:func:`pop3d.pipeline.poses.poses_at_video_frames`).
    body_pts : (B, P, 3) float64, body mm (:func:`body_points`)
    species : pop3d.species.Species
    cameras : list of C :class:`pop3d.camera.Camera`
    clamp : bool, clamp boxes to the image (not in the published data)

    Returns
    -------
    Propagation
    """
    X = world_points(poses.R, poses.t, body_pts, species.point_body)
    p2, vis, box = project_all(X, cameras, species.point_is_marker, clamp=clamp, chunk=chunk, dtype=dtype)
    return Propagation(list(poses.birds), list(species.point_names), np.asarray(poses.frames, np.int64),
                       X, p2, vis, box)
