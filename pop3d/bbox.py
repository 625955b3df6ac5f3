"""Bounding boxes: the published 3D-POP rule, and clean boxes for export.

Published rule (of the 3D-POP reference code, verified on the published data): per camera,
frame and bird, over **all** P projected points (markers included, before the
out-of-image NaN test): ``x = minx - 60``, ``y = miny - 40``, right ``maxx + 60``,
bottom ``maxy + 60``; negative corner coordinates are clamped to 0 (both corners),
the right/bottom edges are **not** clamped to the image; when any marker is NaN
(the pose is missing) the previous frame's box is repeated (forward fill), and
boxes are NaN until the first valid frame. These quirks are reproduced only where
the published layout is written; export computes boxes afresh from visible
points, clamped to the image (:func:`pop3d.export.boxes.export_boxes`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["published_bbox", "forward_fill", "rule_boxes"]


def forward_fill(values, valid, axis: int = 0) -> np.ndarray:
    """Repeat the last valid entry along ``axis`` (NaN before the first one).

    Parameters
    ----------
    values : (F, ..., D) float
    valid : (F, ...) bool, broadcastable to ``values`` without its last axis.
    """
    values = np.moveaxis(np.asarray(values, dtype=np.float64), axis, 0)
    valid = np.moveaxis(np.asarray(valid, dtype=bool), axis, 0)
    f = values.shape[0]
    idx = np.where(valid, np.arange(f).reshape((f,) + (1,) * (valid.ndim - 1)), -1)
    idx = np.maximum.accumulate(idx, axis=0)
    gathered = np.take_along_axis(values, np.maximum(idx, 0)[..., None], axis=0)
    gathered[idx < 0] = np.nan
    return np.moveaxis(gathered, 0, axis)


def rule_boxes(u, v, valid, offset: float, top: float, clamp_to=None) -> np.ndarray:
    """The published box rule on one block: the points' extent, widened and clamped at 0.

    ``x = max(min u - offset, 0)``, ``y = max(min v - top, 0)``, right and bottom edges
    ``max(max u + offset, 0)`` and ``max(max v + offset, 0)`` (also ``<= clamp_to`` (W, H) when
    given); NaN points are ignored.

    Parameters
    ----------
    u, v : (..., P) float64 px, NaN = missing
    valid : (...) bool, where a box is defined (elsewhere NaN)
    offset, top : float, margins in px (60 and 40 in the reference)

    Returns
    -------
    (..., 4) float64: x, y, w, h in px.
    """
    lx = np.maximum(np.fmin.reduce(u, axis=-1) - offset, 0)
    ly = np.maximum(np.fmin.reduce(v, axis=-1) - top, 0)
    rx = np.maximum(np.fmax.reduce(u, axis=-1) + offset, 0)
    ry = np.maximum(np.fmax.reduce(v, axis=-1) + offset, 0)
    if clamp_to is not None:
        np.minimum(rx, clamp_to[0], out=rx)
        np.minimum(ry, clamp_to[1], out=ry)
    box = np.stack([lx, ly, rx - lx, ry - ly], axis=-1)
    box[~np.asarray(valid, bool)] = np.nan
    return box


def published_bbox(points2d, marker_mask, offset: float = 60.0, top: float | None = None,
                   clamp_to=None) -> np.ndarray:
    """Boxes by the published rule.

    Parameters
    ----------
    points2d : (F, B, P, 2) float, px, projections of every point (not NaN-ed off image).
    marker_mask : (P,) bool, which points are markers.
    offset : float
        Margin in px (60 in the reference).
    top : float, optional
        Top margin; default ``offset - round(offset / 3)`` (40 px).
    clamp_to : (W, H), optional
        Also clamp the right/bottom edges to the image (not in the published data).

    Returns
    -------
    (F, B, 4) float64: x, y, w, h in px; NaN before the first valid frame.
    """
    p = np.asarray(points2d, dtype=np.float64)
    top = offset - round(offset / 3) if top is None else top
    valid = np.all(np.isfinite(p[:, :, np.asarray(marker_mask)]), axis=(2, 3))
    p = np.where(np.isfinite(p), p, np.nan)
    box = rule_boxes(p[..., 0], p[..., 1], valid, offset, top, clamp_to)
    return forward_fill(box, valid, axis=0)
