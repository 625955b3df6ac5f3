"""The one place that converts between OpenCV pixels and pyqtgraph image coordinates.

Conventions (see ``docs/architecture.md``):

* OpenCV / pop3d: pixel centres at integer coordinates; pixel (0, 0) spans
  [-0.5, 0.5]^2. Every ``*_px`` array in pop3d uses this.
* pyqtgraph ``ImageItem``: pixel i spans [i, i+1); its centre is at i + 0.5.
* Proxies (downscaled frames): with s = proxy width / original width,
  ``x_proxy = (x + 0.5) * s - 0.5``.

Every video view's scene is in *original* image units of the ImageItem
convention ("scene px"): an original pixel j spans [j, j+1). A proxy image of
size (w, h) is shown with :func:`image_rect` spanning the original size, so
its pixel i spans [i / s, (i + 1) / s), which is exactly the proxy formula
above. Overlays therefore only need :func:`cv_to_scene`, whatever the decoded
size.
"""

from __future__ import annotations

import numpy as np

__all__ = ["HALF", "cv_to_scene", "scene_to_cv", "to_proxy", "from_proxy", "image_rect"]

#: shift between the two conventions, px
HALF = 0.5


def cv_to_scene(xy):
    """OpenCV pixel coordinates -> scene coordinates of a video view.

    Parameters
    ----------
    xy : (..., 2) float64, px (OpenCV, original image)

    Returns
    -------
    (..., 2) float64, scene px (pixel j spans [j, j+1)); NaN stays NaN.
    """
    return np.asarray(xy, dtype=np.float64) + HALF


def scene_to_cv(xy):
    """Scene coordinates of a video view -> OpenCV pixels of the original image.

    Parameters
    ----------
    xy : (..., 2) float64, scene px

    Returns
    -------
    (..., 2) float64, px (OpenCV, original image)
    """
    return np.asarray(xy, dtype=np.float64) - HALF


def to_proxy(xy, scale):
    """Original OpenCV pixels -> OpenCV pixels of a frame scaled by ``scale``.

    Parameters
    ----------
    xy : (..., 2) float64, px (original)
    scale : float or (2,) float
        s = proxy width / original width (or (sx, sy)).

    Returns
    -------
    (..., 2) float64, px (proxy): ``(xy + 0.5) * s - 0.5``.
    """
    return (np.asarray(xy, dtype=np.float64) + HALF) * np.asarray(scale, dtype=np.float64) - HALF


def from_proxy(xy, scale):
    """Inverse of :func:`to_proxy`: proxy OpenCV pixels -> original OpenCV pixels."""
    return (np.asarray(xy, dtype=np.float64) + HALF) / np.asarray(scale, dtype=np.float64) - HALF


def image_rect(original_size) -> tuple[float, float, float, float]:
    """Scene rectangle (x, y, w, h) in which to show a decoded frame of any size.

    Parameters
    ----------
    original_size : (W, H) int
        Size of the original video in px.

    Returns
    -------
    (0, 0, W, H): pass to ``ImageItem.setRect`` so a proxy frame covers
    exactly the area of the original one.
    """
    w, h = original_size
    return 0.0, 0.0, float(w), float(h)
