"""Export boxes and crop windows.

Export boxes are computed afresh from the keypoints that lie in the image (the
published boxes are forward-filled, include markers and are not clamped, so
they are never used here). Boxes are in *edge* coordinates, as COCO and YOLO
expect: the image spans [0, W] x [0, H], so keypoint ``x`` (OpenCV pixel
centre) is the point ``x + 0.5`` in box coordinates.

A crop window is an integer pixel offset and side length in the source frame,
scaled to the output size; :func:`to_crop` / :func:`from_crop` map keypoints
between the two exactly (pixel-centre aware, like ``cv2.resize``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["export_boxes", "box_overlap", "CropWindow", "crop_window", "crop_windows", "to_crop",
           "from_crop", "box_to_crop", "points_to_crops", "boxes_to_crops", "clamp_boxes"]


def export_boxes(points2d, labelled, image_sizes, margin: float = 0.1,
                 min_margin: float = 2.0) -> np.ndarray:
    """Boxes around the labelled keypoints, with a margin, clamped to the image.

    Parameters
    ----------
    points2d : (C, ..., K, 2) float64, px (OpenCV centres); NaN = missing.
    labelled : (C, ..., K) bool
        Points that count (in the image; occluded points included by default).
    image_sizes : (C, 2) int, (W, H) px.
    margin : float
        Margin on every side as a fraction of the larger side of the tight box.
    min_margin : float
        Smallest margin in px.

    Returns
    -------
    (C, ..., 4) float64: x, y, w, h in edge coordinates (image = [0, W] x [0, H]);
    NaN where no keypoint is labelled.
    """
    p = np.where(labelled[..., None], np.asarray(points2d, dtype=np.float64), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)               # all-NaN slices
        lo = np.nanmin(p, axis=-2) + 0.5
        hi = np.nanmax(p, axis=-2) + 0.5
    m = np.maximum(margin * (hi - lo).max(axis=-1, keepdims=True), min_margin)
    box = np.concatenate([lo - m, hi + m], axis=-1)
    return clamp_boxes(box, image_sizes, corners=True)


def clamp_boxes(box, image_sizes, corners: bool = False) -> np.ndarray:
    """Clamp boxes to their image.

    Parameters
    ----------
    box : (C, ..., 4) float64, x0, y0, x1, y1 if ``corners`` else x, y, w, h (edge coordinates).
    image_sizes : (C, 2) int, or (2,) for one image size.

    Returns
    -------
    (C, ..., 4) float64 x, y, w, h, clamped to [0, W] x [0, H].
    """
    b = np.asarray(box, dtype=np.float64)
    if not corners:
        b = np.concatenate([b[..., :2], b[..., :2] + b[..., 2:]], axis=-1)
    size = np.asarray(image_sizes, dtype=np.float64)
    if size.ndim == 2:
        size = size.reshape((-1,) + (1,) * (b.ndim - 2) + (2,))
    x0y0 = np.clip(b[..., :2], 0.0, size)
    x1y1 = np.clip(b[..., 2:], 0.0, size)
    return np.concatenate([x0y0, x1y1 - x0y0], axis=-1)


def box_overlap(boxes) -> np.ndarray:
    """Largest fraction of each box covered by another box in the same image.

    Parameters
    ----------
    boxes : (..., B, 4) float64, x, y, w, h; NaN = no box.

    Returns
    -------
    (..., B) float64 in [0, 1]: max over b' != b of area(b & b') / area(b); 0 without boxes.
    """
    b = np.asarray(boxes, dtype=np.float64)
    x0, y0 = b[..., 0], b[..., 1]
    x1, y1 = x0 + b[..., 2], y0 + b[..., 3]
    iw = (np.minimum(x1[..., :, None], x1[..., None, :])
          - np.maximum(x0[..., :, None], x0[..., None, :]))
    ih = (np.minimum(y1[..., :, None], y1[..., None, :])
          - np.maximum(y0[..., :, None], y0[..., None, :]))
    inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)               # (..., B, B)
    area = (b[..., 2] * b[..., 3])[..., :, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(area > 0, inter / area, 0.0)
    n = b.shape[-2]
    frac = np.where(np.eye(n, dtype=bool), 0.0, np.nan_to_num(frac, nan=0.0))
    return frac.max(axis=-1) if n else np.zeros(b.shape[:-1])


@dataclass(frozen=True)
class CropWindow:
    """A square crop of a frame, scaled to the output size.

    Attributes
    ----------
    x0, y0 : int
        Source pixel index of the crop's top-left pixel (may be negative: padded).
    side : int
        Side of the crop in source px.
    out : int
        Side of the output image in px; scale = out / side.
    """

    x0: int
    y0: int
    side: int
    out: int

    @property
    def scale(self) -> float:
        """Output px per source px."""
        return self.out / self.side

    def as_list(self) -> list:
        """[x0, y0, side, out], as stored in the annotation files."""
        return [self.x0, self.y0, self.side, self.out]


def crop_windows(boxes, margin: float = 0.25, out: int | None = 256,
                 min_side: int = 16) -> np.ndarray:
    """Square crops around boxes, vectorised.

    Parameters
    ----------
    boxes : (N, 4) float, x, y, w, h in edge coordinates.
    margin : float
        Extra side length as a fraction of each box's larger side.
    out : int or None
        Output side in px; None keeps the source resolution.
    min_side : int
        Smallest crop side in source px.

    Returns
    -------
    (N, 4) int64: x0, y0 (source pixel index of the crop's top-left pixel), side, out.
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    side = np.maximum(np.ceil(np.maximum(b[:, 2], b[:, 3]) * (1.0 + margin)), min_side)
    x0 = np.floor(b[:, 0] + b[:, 2] / 2.0 - side / 2.0)
    y0 = np.floor(b[:, 1] + b[:, 3] / 2.0 - side / 2.0)
    o = side if not out else np.full_like(side, int(out))
    return np.stack([x0, y0, side, o], axis=-1).astype(np.int64)


def crop_window(box, margin: float = 0.25, out: int | None = 256, min_side: int = 16) -> CropWindow:
    """Square crop around one box (x, y, w, h, edge coordinates); see :func:`crop_windows`."""
    return CropWindow(*(int(v) for v in crop_windows([box], margin, out, min_side)[0]))


def to_crop(points, window: CropWindow) -> np.ndarray:
    """Source px -> crop px (pixel centres), (..., 2) -> (..., 2)."""
    p = np.asarray(points, dtype=np.float64)
    off = np.array([window.x0, window.y0], dtype=np.float64)
    return (p - off + 0.5) * window.scale - 0.5


def from_crop(points, window: CropWindow) -> np.ndarray:
    """Crop px -> source px (pixel centres), inverse of :func:`to_crop`."""
    p = np.asarray(points, dtype=np.float64)
    off = np.array([window.x0, window.y0], dtype=np.float64)
    return (p + 0.5) / window.scale - 0.5 + off


def box_to_crop(box, window: CropWindow) -> np.ndarray:
    """Edge-coordinate box x, y, w, h in the source -> in the crop, clamped to the crop."""
    return boxes_to_crops(np.asarray(box, dtype=np.float64)[None],
                          np.asarray([window.as_list()]))[0]


def points_to_crops(points, windows) -> np.ndarray:
    """Source px -> crop px for many crops: (N, ..., 2) with windows (N, 4) [x0, y0, side, out]."""
    p = np.asarray(points, dtype=np.float64)
    w = np.asarray(windows, dtype=np.float64).reshape((-1,) + (1,) * (p.ndim - 2) + (4,))
    scale = (w[..., 3] / w[..., 2])[..., None]
    return (p - w[..., :2] + 0.5) * scale - 0.5


def boxes_to_crops(boxes, windows) -> np.ndarray:
    """Edge-coordinate boxes (N, 4) into their crops (N, 4) [x0, y0, side, out], clamped."""
    b = np.asarray(boxes, dtype=np.float64)
    w = np.asarray(windows, dtype=np.float64)
    s = w[:, 3] / w[:, 2]
    x0 = (b[:, 0] - w[:, 0]) * s
    y0 = (b[:, 1] - w[:, 1]) * s
    c = np.stack([x0, y0, x0 + b[:, 2] * s, y0 + b[:, 3] * s], axis=-1)
    out = w[:, 3:4]
    lo = np.clip(c[:, :2], 0.0, out)
    hi = np.clip(c[:, 2:], 0.0, out)
    return np.concatenate([lo, hi - lo], axis=-1)
