"""Origin and orientation of every rigid body of every bird at one frame (the 3D panel's axes).

GUI-free: numpy only.
"""

from __future__ import annotations

import numpy as np

__all__ = ["body_axes", "marker_reference"]


def body_axes(points3d, species, frame: int, cache: dict) -> tuple[np.ndarray, np.ndarray]:
    """Origin and orientation of every rigid body at one frame.

    The orientation is the rigid fit (Kabsch, :func:`pop3d.pipeline.kabsch.kabsch`)
    of the body's marker layout at its first complete frame onto the current
    markers, so the axes turn with the body; the origin is the fitted marker centroid.

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing
    species : pop3d.species.Species
    frame : int
    cache : dict
        Body index -> :func:`marker_reference`, filled on first use (the caller empties it
        when the points change).

    Returns
    -------
    origin : (B, NB, 3) float64, world mm, NaN = missing
    rotation : (B, NB, 3, 3) float64, NaN = missing
    """
    from ..pipeline.kabsch import kabsch

    nbirds, nb = points3d.shape[1], len(species.bodies)
    origin = np.full((nbirds, nb, 3), np.nan)
    rot = np.full((nbirds, nb, 3, 3), np.nan)
    for bi in range(nb):
        ii = species.body_marker_index(bi)
        if bi not in cache:
            cache[bi] = marker_reference(points3d, ii)
        fit = kabsch(cache[bi], points3d[frame][:, ii])  # (B, M, 3) centred onto (B, M, 3)
        rot[:, bi] = fit.R
        origin[:, bi] = fit.t  # the template is centred: its origin is the marker centroid
    return origin, rot


def marker_reference(points3d, idx: np.ndarray) -> np.ndarray:
    """(B, M, 3) world mm: the markers ``idx`` of each bird at its first complete frame, centred."""
    pts = points3d[:, :, idx]  # (F, B, M, 3)
    full = np.isfinite(pts).all(axis=(-1, -2))  # (F, B)
    first = np.argmax(full, axis=0)
    layout = pts[first, np.arange(pts.shape[1])]
    layout = layout - layout.mean(axis=1, keepdims=True)
    layout[~full.any(axis=0)] = np.nan
    return layout
