"""app.pixels: the one OpenCV <-> ImageItem conversion, on originals and proxies."""

import numpy as np
import pytest

from app import pixels
from pop3d.camera import scale_pixels


def test_cv_scene_round_trip():
    xy = np.array([[0.0, 0.0], [1919.25, 3.5], [np.nan, 2.0]])
    s = pixels.cv_to_scene(xy)
    assert np.allclose(s[:2], xy[:2] + 0.5)
    assert np.isnan(s[2, 0])
    assert np.allclose(pixels.scene_to_cv(s)[:2], xy[:2])


@pytest.mark.parametrize("scale", [0.25, 0.5, 960 / 3840])
def test_proxy_formula_matches_pop3d(scale):
    xy = np.random.default_rng(0).uniform(0, 3840, (50, 2))
    assert np.allclose(pixels.to_proxy(xy, scale), scale_pixels(xy, scale))
    assert np.allclose(pixels.from_proxy(pixels.to_proxy(xy, scale), scale), xy)
    # plain x * s would be off by (1 - s) / 2 px; at 4K -> 960 that is 0.375 proxy px (1.5 original px)
    assert np.abs(pixels.to_proxy(xy, scale) - xy * scale).max() == pytest.approx(0.5 - 0.5 * scale)


@pytest.mark.parametrize("shape", [(2160, 3840), (540, 960), (180, 320)])
def test_image_rect_places_any_decoded_size(qapp, shape):
    """An ImageItem of any decoded size over image_rect(original): pixel centres land where OpenCV says."""
    import pyqtgraph as pg
    from PySide6 import QtCore

    original = (3840, 2160)
    item = pg.ImageItem(np.zeros(shape + (3,), np.uint8), axisOrder="row-major")
    item.setRect(QtCore.QRectF(*pixels.image_rect(original)))
    s = shape[1] / original[0]
    for i, j in [(0, 0), (shape[1] - 1, shape[0] - 1), (7, 3)]:
        centre = item.mapToParent(QtCore.QPointF(i + 0.5, j + 0.5))  # item pixel (i, j) centre
        want = pixels.from_proxy(np.array([i, j], float), s)  # OpenCV original px of that centre
        got = pixels.scene_to_cv(np.array([centre.x(), centre.y()]))
        assert np.abs(got - want).max() < 0.05
