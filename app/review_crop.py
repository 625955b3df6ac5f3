"""ReviewCrops: one camera's flagged bird side by side (annotation | prediction), zoomable.

The two panes show the same pixels with different points: the propagated
keypoints (left, circles) and the detector's predictions (right, crosses). Their
views are linked, so zooming (mouse wheel, the +/- buttons, "fit") or panning one
moves both. Pixels come from one of two places, and a label says which:

* ``proxy``: the playback frame as the video view decoded it, shown at once;
* ``full``: a :class:`pop3d.video.crops.Crop` of the ORIGINAL video at its own
  resolution (frame-exact decode), which replaces the proxy when it arrives.

Scene coordinates are original-image px in the ImageItem convention
(:mod:`app.pixels`): a proxy frame is stretched over the whole original image, a
crop over its own source rectangle, so points need only ``cv_to_scene``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from .pixels import cv_to_scene, image_rect

if TYPE_CHECKING:
    from pop3d.video.crops import Crop


__all__ = ["ReviewCrops"]

_ZOOM_STEP = 1.5


class ReviewCrops(QtWidgets.QWidget):
    """The review dock's side-by-side crops of one camera.

    Attributes
    ----------
    resolution : str
        ``"full"`` (a full-resolution crop is on screen), ``"proxy"`` (the playback
        frame) or ``"none"`` (nothing decoded yet).
    crop : pop3d.video.crops.Crop or None
        The full-resolution crop on screen.
    shown_key : tuple or None
        (camera, frame, box) shown; the view is fitted to the box when it changes.
    """

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.resolution, self.crop, self.shown_key = "none", None, None
        self._fit_rect: QtCore.QRectF | None = None
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(2)
        lay.addLayout(self._build_bar())
        self.plots = pg.GraphicsLayoutWidget(self)
        self.plots.setMinimumHeight(200)
        lay.addWidget(self.plots, 1)
        self.boxes, self.images, self.points = [], [], []
        for col, (title, symbol) in enumerate((("annotation (propagated)", "o"), ("prediction (detector)", "x"))):
            self.plots.addLabel(title, row=0, col=col, size="8pt")
            vb = self.plots.addViewBox(row=1, col=col, lockAspect=True, invertY=True, enableMenu=False)
            vb.setBackgroundColor((16, 16, 18))
            img = pg.ImageItem(axisOrder="row-major")
            sc = pg.ScatterPlotItem(size=9 if symbol == "o" else 11, pxMode=True, symbol=symbol)
            sc.setZValue(10)
            vb.addItem(img)
            vb.addItem(sc)
            self.boxes.append(vb)
            self.images.append(img)
            self.points.append(sc)
        self.boxes[1].setXLink(self.boxes[0])
        self.boxes[1].setYLink(self.boxes[0])

    def _build_bar(self):
        row = QtWidgets.QHBoxLayout()
        self.label = QtWidgets.QLabel("no flag selected", self)
        row.addWidget(self.label, 1)
        self.zoom_buttons = {}
        for name, text, tip in (("out", "-", "zoom out"), ("in", "+", "zoom in (or the mouse wheel)"),
                                ("fit", "fit", "show the bird's box")):
            b = QtWidgets.QToolButton(self)
            b.setText(text)
            b.setToolTip(tip)
            b.clicked.connect(lambda _=False, n=name: self.zoom_by(_ZOOM_STEP if n == "in" else 1 / _ZOOM_STEP)
                              if n != "fit" else self.fit())
            row.addWidget(b)
            self.zoom_buttons[name] = b
        return row

    # ------------------------------------------------------------ zoom
    def zoom(self) -> float:
        """Magnification relative to the fitted box (1.0 after :meth:`fit`, 2.0 = twice as big)."""
        if self._fit_rect is None:
            return 1.0
        (x0, x1), _ = self.boxes[0].viewRange()
        return self._fit_rect.width() / max(x1 - x0, 1e-9)

    def zoom_by(self, factor: float) -> None:
        """Magnify both panes by ``factor`` about their centre (> 1 zooms in)."""
        s = 1.0 / float(factor)
        self.boxes[0].scaleBy((s, s))

    def fit(self) -> None:
        """Show the bird's box (with its margin) in both panes."""
        if self._fit_rect is not None:
            self.boxes[0].setRange(self._fit_rect, padding=0.02)

    def source_pixels_per_screen_pixel(self) -> float:
        """Source px per screen px in the left pane (< 1 means each source pixel is bigger than a screen pixel)."""
        (x0, x1), _ = self.boxes[0].viewRange()
        return (x1 - x0) / max(self.boxes[0].width(), 1.0)

    # ------------------------------------------------------------ showing
    def show_crop(self, key: tuple, cam_size: tuple[int, int], box: np.ndarray | None,
                  annotation_px: np.ndarray | None, prediction_px: np.ndarray | None, color: tuple[int, int, int],
                  crop: Crop | None = None, proxy_image: np.ndarray | None = None, failed: str | None = None) -> None:
        """Show one camera's bird.

        Parameters
        ----------
        key : tuple
            (camera, frame, box) identity of what is shown; a new key refits the view.
        cam_size : (W, H) int
            Original image size, px.
        box : (4,) float or None
            Bird box x, y, w, h px (original); None shows the whole frame.
        annotation_px, prediction_px : (K, 2) float or None
            Points in original px (NaN = missing).
        color : (3,) int
            The bird's identity colour.
        crop : pop3d.video.crops.Crop, optional
            Full-resolution pixels (preferred).
        proxy_image : (h, w, 3) uint8, optional
            The playback frame of any size, stretched over the whole original image.
        failed : str, optional
            Why the full-resolution crop cannot be made (shown instead of "loading").
        """
        if crop is not None:
            self._set_pixels(crop.image, (crop.x0, crop.y0, crop.width, crop.height))
            self.resolution, self.crop = "full", crop
        elif proxy_image is not None:
            self._set_pixels(proxy_image, image_rect(cam_size))
            self.resolution, self.crop = "proxy", None
        else:
            for img in self.images:
                img.clear()
            self.resolution, self.crop = "none", None
        self._set_points(annotation_px, prediction_px, color)
        self._set_label(cam_size, proxy_image, box is not None and np.isfinite(box).all())
        if failed and self.resolution != "full":
            self.label.setText(f"{self.resolution}: full resolution unavailable: {failed}")
        if key != self.shown_key:
            self.shown_key = key
            self._fit_rect = self._rect_for(box, cam_size, crop)
            self.fit()

    def clear(self, text: str = "no flag selected") -> None:
        """Show nothing."""
        for img, sc in zip(self.images, self.points):
            img.clear()
            sc.setData(pos=np.zeros((0, 2)))
        self.resolution, self.crop, self.shown_key = "none", None, None
        self.label.setText(text)

    def _set_pixels(self, image, rect) -> None:
        for img in self.images:
            img.setImage(image, autoLevels=False)  # uint8 without levels: no per-frame conversion
            img.setRect(QtCore.QRectF(*(float(v) for v in rect)))

    def _set_points(self, annotation_px, prediction_px, color) -> None:
        for sc, pts in zip(self.points, (annotation_px, prediction_px)):
            p = cv_to_scene(np.zeros((0, 2)) if pts is None else np.asarray(pts, float).reshape(-1, 2))
            p = p[np.isfinite(p).all(-1)]
            sc.setData(pos=p, brush=pg.mkBrush(*color, 90), pen=pg.mkPen(*color, width=2))

    def _set_label(self, cam_size, proxy_image, has_box: bool) -> None:
        w, h = cam_size
        if self.resolution == "full":
            c = self.crop
            text = f"full resolution {w}x{h}: crop {c.width}x{c.height} px at ({c.x0}, {c.y0})"
        elif self.resolution == "proxy":
            ph, pw = proxy_image.shape[:2]
            text = (f"proxy {pw}x{ph} (full resolution {w}x{h} loading...)" if has_box else
                    f"proxy {pw}x{ph}: no box for this bird in this camera (whole frame)")
        else:
            text = "decoding..." if has_box else "no box for this bird in this camera"
        self.label.setText(text)

    @staticmethod
    def _rect_for(box, cam_size, crop) -> QtCore.QRectF:
        if crop is not None:
            return QtCore.QRectF(crop.x0, crop.y0, crop.width, crop.height)
        if box is not None and np.isfinite(box).all():
            from pop3d.video.crops import crop_bounds  # lazy: imports av (~125-200 ms), not needed without videos

            x0, y0, x1, y1 = crop_bounds(box, cam_size)
            return QtCore.QRectF(x0, y0, x1 - x0, y1 - y0)
        return QtCore.QRectF(*image_rect(cam_size))
