"""Which frames to annotate: diverse head and body orientations, seen well by the cameras.

A keypoint template is solved in each rigid body's frame, so clicks help most
when they come from many different orientations of the body relative to the
cameras (rays from different sides). :func:`suggest_frames`:

1. orientation of every rigid body per frame: the rigid fit
   (:func:`pop3d.pipeline.kabsch.kabsch`) of the body's marker layout at its
   first complete frame onto the markers of that frame;
2. view quality per frame: how many cameras see every marker of the bird
   inside the image with a margin (``margin`` of the image size), times the
   bird's apparent size in the worst of those cameras (bigger is easier to click);
3. greedy farthest-point sampling over frames with at least ``min_views`` good
   views: the next frame is the one whose orientations (all bodies, geodesic
   angle) are farthest from every frame already chosen or already annotated,
   weighted by its view quality.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pop3d.errors import Pop3dError
from pop3d.pipeline.kabsch import kabsch

__all__ = ["Suggestion", "body_rotations", "view_quality", "suggest_frames"]


@dataclass(frozen=True)
class Suggestion:
    """Frames suggested for annotation, best first.

    Attributes
    ----------
    frames : (N,) int64, video frames
    novelty_deg : (N,) float64, smallest orientation difference (largest over the bodies,
        degrees) to the frames chosen before it (NaN for the first with nothing annotated)
    views : (N,) int64, cameras that see the bird well
    """

    frames: np.ndarray
    novelty_deg: np.ndarray
    views: np.ndarray


def body_rotations(points3d, species, bird: int) -> np.ndarray:
    """(F, NB, 3, 3) float64 body -> world rotation per frame; NaN where the body has no fit.

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing
    species : pop3d.species.Species
    bird : int, index into B
    """
    F = points3d.shape[0]
    out = np.full((F, len(species.bodies), 3, 3), np.nan)
    for j in range(len(species.bodies)):
        m = points3d[:, bird, species.body_marker_index(j)]  # (F, M, 3)
        full = np.isfinite(m).all((1, 2))
        if not full.any():
            continue
        ref = m[np.argmax(full)]
        out[:, j] = kabsch(ref - ref.mean(0), m).R
    return out


def view_quality(points3d, cameras, species, bird: int, margin: float = 0.02):
    """How well the cameras see a bird per frame.

    Returns
    -------
    views : (F,) int64, cameras that see every marker of the bird inside the image
        (``margin`` x image size away from the border) and in front
    size_px : (F,) float64, the bird's smallest box diagonal over those cameras, px (NaN if none)
    """
    mk = points3d[:, bird, np.asarray(species.point_is_marker, bool)]  # (F, M, 3)
    F = mk.shape[0]
    views = np.zeros(F, np.int64)
    size = np.full(F, np.inf)
    for cam in cameras:
        W, H = cam.size
        uv = cam.project(mk)  # (F, M, 2)
        front = cam.in_front(mk.reshape(-1, 3)).reshape(mk.shape[:2])
        inside = ((uv[..., 0] >= margin * W) & (uv[..., 0] <= (1 - margin) * W)
                  & (uv[..., 1] >= margin * H) & (uv[..., 1] <= (1 - margin) * H) & front)
        good = inside.all(-1) & np.isfinite(uv).all((-1, -2))
        with np.errstate(invalid="ignore"):
            diag = np.linalg.norm(uv.max(1) - uv.min(1), axis=-1)  # used where every point is finite only
        views += good
        size = np.where(good, np.fmin(size, diag), size)
    return views, np.where(np.isfinite(size), size, np.nan)


def _angles(Ra, Rb) -> np.ndarray:
    """Geodesic angles (radians) between rotations (..., 3, 3) and (..., 3, 3), broadcast."""
    tr = np.einsum("...ij,...ij->...", Ra, Rb)
    return np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0))


def suggest_frames(points3d, cameras, species, bird: int, n: int = 10, annotated=(), min_views: int = 2,
                   min_gap: int = 5) -> Suggestion:
    """Pick ``n`` frames to annotate for one bird (see the module docstring).

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing
    cameras : sequence of C Camera
    species : pop3d.species.Species
    bird : int, index into B
    n : int, frames to suggest
    annotated : iterable of int, frames already annotated (the suggestions differ from them)
    min_views : int, cameras that must see the bird well
    min_gap : int, suggested frames are at least this many frames from each other and the annotated ones
    """
    points3d = np.asarray(points3d, np.float64)
    if not 0 <= bird < points3d.shape[1]:
        raise Pop3dError(f"bird index {bird} out of range 0..{points3d.shape[1] - 1}")
    R = body_rotations(points3d, species, bird)  # (F, NB, 3, 3)
    views, size = view_quality(points3d, cameras, species, bird)
    cand = (views >= min_views) & np.isfinite(R).all((1, 2, 3))
    F = len(views)
    smax = float(np.nanmax(np.where(cand, size, np.nan))) if cand.any() else 1.0
    weight = np.where(cand, views / max(len(cameras), 1) * np.sqrt(np.nan_to_num(size) / smax), 0.0)
    dist = np.full(F, np.inf)  # smallest distance (rad) to a chosen frame
    frames_idx = np.arange(F)
    blocked = np.zeros(F, bool)

    def take(f):
        nonlocal dist
        d = _angles(R, R[f][None]).max(-1)  # (F,) worst body
        dist = np.fmin(dist, np.where(np.isfinite(d), d, np.inf))
        blocked[np.abs(frames_idx - f) < min_gap] = True

    for f in annotated:
        if 0 <= int(f) < F and np.isfinite(R[int(f)]).all():
            take(int(f))
    chosen, novelty = [], []
    for _ in range(int(n)):
        ok = cand & ~blocked
        if not ok.any():
            break
        score = np.where(ok, np.where(np.isfinite(dist), dist, np.pi) * (0.5 + weight), -np.inf)
        f = int(np.argmax(score))
        novelty.append(np.degrees(dist[f]) if np.isfinite(dist[f]) else np.nan)
        chosen.append(f)
        take(f)
    ch = np.asarray(chosen, np.int64)
    return Suggestion(ch, np.asarray(novelty, np.float64), views[ch] if len(ch) else np.zeros(0, np.int64))
