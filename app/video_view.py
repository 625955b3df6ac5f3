"""VideoView: one camera's frame at the current frame, with per-bird overlays.

The scene is in original-image units of the ImageItem convention (see
:mod:`app.pixels`): decoded frames of any size (originals or proxies) are
stretched over ``image_rect(camera.size)``, and every overlay is placed with
``cv_to_scene``. Overlays are drawn from the session arrays of the frame whose
image is on screen, so image and overlays never disagree.

Overlays, each toggleable (:meth:`set_overlay`): ``keypoints``, ``skeleton``,
``markers``, ``boxes`` (with the bird ID), ``predictions`` (detector). Mouse:
wheel zooms, drag pans, double click asks to maximise. ``follow`` keeps the
selected bird's box in view (a zoomed crop that follows it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from .colors import bird_color
from .pixels import cv_to_scene, image_rect, scene_to_cv

__all__ = ["VideoView", "OVERLAYS"]

#: overlay names, in menu order
OVERLAYS = ("keypoints", "skeleton", "markers", "boxes", "predictions")


@dataclass
class _BirdItems:
    skeleton: pg.PlotCurveItem
    box: pg.PlotCurveItem
    label: QtWidgets.QGraphicsSimpleTextItem


class VideoView(pg.GraphicsLayoutWidget):
    """One camera of a :class:`~pop3d.state.session.Session`.

    Parameters
    ----------
    session : Session
    camera : int
        Camera index into ``session.cameras``.
    source : FrameSource, optional
        Decoded frames; without one the view shows overlays on a blank frame.
    parent : QWidget, optional

    Attributes
    ----------
    shown_frame : int
        Frame whose image and overlays are on screen (-1 before the first).
    image : (H, W, 3) uint8 or None
        The image on screen (as decoded, e.g. proxy size).
    """

    shown = QtCore.Signal(int, int)  # camera, frame
    maximise_requested = QtCore.Signal(int)

    def __init__(self, session, camera: int, source=None, parent=None) -> None:
        super().__init__(parent)
        self.setBackground((16, 16, 18))
        self.session = session
        self.camera = int(camera)
        self.cam = session.cameras[self.camera]
        self.source = source
        self.shown_frame = -1
        self.image: np.ndarray | None = None
        self.follow = False
        self.paused = True  # the main window clears it during playback
        self.full_res = False  # whether the image on screen is a full-resolution decode
        self.visible_overlays = {name: True for name in OVERLAYS}
        self._title = QtWidgets.QLabel(self.cam.name or f"camera {camera + 1}", self)
        self._title.setStyleSheet("color: #e0e0e0; background: rgba(0, 0, 0, 140); padding: 1px 4px;")
        self._title.move(4, 4)
        self.vb = self.addViewBox(row=0, col=0, lockAspect=True, invertY=True, enableMenu=False)
        self.vb.setDefaultPadding(0.0)
        self.image_item = pg.ImageItem(axisOrder="row-major")
        self.vb.addItem(self.image_item)
        self._blank()
        self._build_overlays()
        self.vb.setRange(QtCore.QRectF(*image_rect(self.cam.size)), padding=0)
        session.playhead.frame_changed.connect(self._on_frame_changed)
        session.selection_changed.connect(self._on_selection_changed)
        session.data_changed.connect(self._on_data_changed)
        if source is not None:
            source.frame_ready.connect(self._on_frame_ready)
            source.full_ready.connect(self._on_full_ready)
            source.failed.connect(self._on_failed)
        self.vb.sigRangeChanged.connect(lambda *_: self._maybe_full())
        self._fit_timer = QtCore.QTimer(self)  # debounces resizes before re-decoding at the new size
        self._fit_timer.setSingleShot(True)
        self._fit_timer.setInterval(150)
        self._fit_timer.timeout.connect(self._fit_decode)
        self._on_frame_changed(session.playhead.frame)

    # ------------------------------------------------------------ public
    def set_overlay(self, name: str, visible: bool) -> None:
        """Show or hide one overlay (see :data:`OVERLAYS`)."""
        if name not in self.visible_overlays:
            raise KeyError(f"unknown overlay {name!r}; one of {OVERLAYS}")
        self.visible_overlays[name] = bool(visible)
        if self.shown_frame >= 0:
            self._draw_overlays(self.shown_frame)

    def set_follow(self, follow: bool) -> None:
        """Keep the selected bird's box in view (True) or show the whole frame (False)."""
        self.follow = bool(follow)
        if not self.follow:
            self.reset_zoom()
        elif self.shown_frame >= 0:
            self._follow(self.shown_frame)

    def reset_zoom(self) -> None:
        """Show the whole frame."""
        self.vb.setRange(QtCore.QRectF(*image_rect(self.cam.size)), padding=0)

    def overlay_points(self, name: str) -> np.ndarray:
        """Scene positions now drawn by an overlay scatter (``keypoints``, ``markers``...).

        Returns
        -------
        (N, 2) float64, scene px (subtract 0.5 for OpenCV px).
        """
        item = self._scatter[name]
        x, y = item.getData()
        return np.stack([x, y], -1) if x is not None else np.zeros((0, 2))

    def show_region(self, center_px, width_px: float) -> None:
        """Zoom to ``width_px`` image pixels around ``center_px`` (OpenCV px of the original image)."""
        x, y = cv_to_scene(np.asarray(center_px, float))
        h = width_px * self.cam.size[1] / self.cam.size[0]
        self.vb.setRange(QtCore.QRectF(x - width_px / 2, y - h / 2, width_px, h), padding=0)

    def add_overlay(self, item, z: float = 100.0) -> None:
        """Draw another tool's graphics item over the image (scene px, see :mod:`app.pixels`)."""
        item.setZValue(z)
        self.vb.addItem(item)

    def scene_to_px(self, scene_pos) -> np.ndarray:
        """A QGraphicsScene position (a mouse event's ``scenePos``) -> (2,) OpenCV px of the original image."""
        p = self.vb.mapSceneToView(scene_pos)
        return scene_to_cv(np.array([p.x(), p.y()]))

    def px_to_widget(self, xy_px) -> QtCore.QPointF:
        """(2,) OpenCV px of the original image -> position in this widget (hit tests, tests)."""
        x, y = cv_to_scene(np.asarray(xy_px, float))
        return QtCore.QPointF(self.mapFromScene(self.vb.mapViewToScene(QtCore.QPointF(x, y))))

    def set_source(self, source) -> None:
        """Switch to another decoder (e.g. a proxy once it exists) and show the current frame."""
        if self.source is not None:
            self.source.frame_ready.disconnect(self._on_frame_ready)
            self.source.full_ready.disconnect(self._on_full_ready)
            self.source.failed.disconnect(self._on_failed)
        self.source = source
        if source is not None:
            source.frame_ready.connect(self._on_frame_ready)
            source.full_ready.connect(self._on_full_ready)
            source.failed.connect(self._on_failed)
        self.full_res = False
        self._on_frame_changed(self.session.playhead.frame)

    def detach(self) -> None:
        """Disconnect from the session and the source (before closing)."""
        self._fit_timer.stop()
        self.session.playhead.frame_changed.disconnect(self._on_frame_changed)
        self.session.selection_changed.disconnect(self._on_selection_changed)
        self.session.data_changed.disconnect(self._on_data_changed)
        if self.source is not None:
            self.source.frame_ready.disconnect(self._on_frame_ready)
            self.source.full_ready.disconnect(self._on_full_ready)
            self.source.failed.disconnect(self._on_failed)

    def closeEvent(self, event):  # noqa: N802 (Qt override)
        self._fit_timer.stop()
        super().closeEvent(event)

    def resizeEvent(self, event):  # noqa: N802 (Qt override)
        super().resizeEvent(event)
        timer = getattr(self, "_fit_timer", None)  # None while the base class is being built
        if timer is not None and self.source is not None:
            timer.start()

    def _fit_decode(self) -> None:
        """Decode at the size the frame is shown (whole-frame view), then show the frame again."""
        w, h = self.cam.size
        vb_w, vb_h = self.vb.width(), self.vb.height()
        shown_w = min(vb_w, vb_h * w / max(h, 1)) * self.devicePixelRatioF()
        if self.source is not None and shown_w > 0 and self.source.fit_width(int(shown_w)):
            self.full_res = False
            self._on_frame_changed(self.session.playhead.frame)

    def mouseDoubleClickEvent(self, event):  # noqa: N802 (Qt override)
        self.maximise_requested.emit(self.camera)
        event.accept()

    # ---------------------------------------------------------- building
    def _blank(self) -> None:
        w, h = self.cam.size
        s = min(1.0, 480.0 / max(w, 1))
        img = np.full((max(2, int(h * s)), max(2, int(w * s)), 3), 40, np.uint8)
        self._set_image(img, full=False)
        self.image = None

    def _build_overlays(self) -> None:
        nb = len(self.session.birds)
        self._brushes = [pg.mkBrush(*bird_color(b)) for b in range(nb)]
        self._pens = [pg.mkPen(*bird_color(b), width=2) for b in range(nb)]
        self._pens_selected = [pg.mkPen(*bird_color(b), width=4) for b in range(nb)]
        self._scatter = {
            "keypoints": pg.ScatterPlotItem(size=6, pen=pg.mkPen(0, 0, 0, 200, width=1), pxMode=True),
            "markers": pg.ScatterPlotItem(size=4, brush=pg.mkBrush(235, 235, 235), pxMode=True),
            "predictions": pg.ScatterPlotItem(size=9, symbol="x", pxMode=True),
        }
        self._label_font = QtGui.QFont()
        self._label_font.setBold(True)
        self._birds = []
        for b in range(nb):
            skel = pg.PlotCurveItem(pen=self._pens[b], connect="pairs")
            box = pg.PlotCurveItem(pen=pg.mkPen(*bird_color(b), width=1))  # solid: dashes paint slowly
            label = QtWidgets.QGraphicsSimpleTextItem(self.session.birds[b])  # cheaper than pg.TextItem
            label.setBrush(QtGui.QBrush(QtGui.QColor(*bird_color(b))))
            label.setFont(self._label_font)
            label.setFlag(QtWidgets.QGraphicsItem.GraphicsItemFlag.ItemIgnoresTransformations)
            label.setTransform(QtGui.QTransform.fromTranslate(0, -label.boundingRect().height()))
            for it in (skel, box, label):
                self.vb.addItem(it)
            self._birds.append(_BirdItems(skel, box, label))
        for it in self._scatter.values():
            self.vb.addItem(it)

    # ----------------------------------------------------------- drawing
    def set_paused(self, paused: bool) -> None:
        """Playback state: full-resolution frames are decoded only while paused."""
        self.paused = bool(paused)
        if self.source is not None and hasattr(self.source, "set_playing"):
            self.source.set_playing(not self.paused)
        self._maybe_full()

    def zoom_factor(self) -> float:
        """How many times the frame is magnified relative to the whole-frame view."""
        (x0, x1), _ = self.vb.viewRange()
        return self.cam.size[0] / max(x1 - x0, 1e-9)

    def _set_image(self, image: np.ndarray, full: bool) -> None:
        self.image = image
        self.full_res = full
        # uint8 RGB without levels: pyqtgraph wraps the array in a QImage without rescaling
        self.image_item.setImage(image, autoLevels=False)
        self.image_item.setRect(QtCore.QRectF(*image_rect(self.cam.size)))

    def _show(self, frame: int, image: np.ndarray | None) -> None:
        if image is not None:
            self._set_image(image, full=False)
        self._draw_overlays(frame)
        if self.follow:
            self._follow(frame)
        self._title.setText(f"{self.cam.name or 'camera'}   frame {frame}")
        self._title.adjustSize()
        self.shown_frame = frame
        self.shown.emit(self.camera, frame)
        self._maybe_full()

    def _maybe_full(self) -> None:
        """Zoomed in and paused on a scaled decode: ask for the full-resolution frame."""
        src = self.source
        if src is None or self.full_res or self.shown_frame < 0 or not self.paused:
            return
        if self.zoom_factor() < 1.5 or src.decoded_size[0] >= self.cam.size[0]:
            return
        image = src.request_full(self.shown_frame)
        if image is not None:
            self._set_image(image, full=True)

    def _draw_overlays(self, frame: int) -> None:
        s, sp, on = self.session, self.session.species, self.visible_overlays
        pts = cv_to_scene(s.points2d[self.camera, frame])  # (B, P, 2)
        nb = pts.shape[0]
        ok = np.isfinite(pts).all(-1)
        birds = np.broadcast_to(np.arange(nb)[:, None], ok.shape)
        kp = ok & ~sp.point_is_marker[None] if on["keypoints"] else np.zeros_like(ok)
        self._scatter["keypoints"].setData(pos=pts[kp], brush=[self._brushes[b] for b in birds[kp]])
        mk = ok & sp.point_is_marker[None] if on["markers"] else np.zeros_like(ok)
        self._scatter["markers"].setData(pos=pts[mk], pen=[self._pens[b] for b in birds[mk]])
        self._draw_predictions(frame)
        edges = sp.skeleton_index
        selected = s.selected_bird
        for b, items in enumerate(self._birds):
            items.skeleton.setPen(self._pens_selected[b] if b == selected else self._pens[b])
            seg = pts[b][edges] if len(edges) else np.zeros((0, 2, 2))  # (E, 2, 2)
            seg = seg[np.isfinite(seg).all(axis=(1, 2))].reshape(-1, 2)
            if not on["skeleton"]:
                seg = seg[:0]
            items.skeleton.setData(seg[:, 0], seg[:, 1], connect="pairs")
            self._draw_box(b, items, frame)

    def _draw_box(self, b: int, items: _BirdItems, frame: int) -> None:
        box = None if self.session.bbox is None else self.session.bbox[self.camera, frame, b]
        if not self.visible_overlays["boxes"] or box is None or not np.isfinite(box).all():
            items.box.setData([], [])
            items.label.setVisible(False)
            return
        x, y = cv_to_scene(box[:2])
        w, h = box[2:]
        items.box.setData([x, x + w, x + w, x, x], [y, y, y + h, y + h, y])
        items.label.setPos(x, y)
        items.label.setVisible(True)

    def _draw_predictions(self, frame: int) -> None:
        pred = self.session.predictions
        item = self._scatter["predictions"]
        if pred is None or not self.visible_overlays["predictions"]:
            item.setData(pos=np.zeros((0, 2)))
            return
        p = cv_to_scene(pred[self.camera, frame])  # (B, K, 2)
        ok = np.isfinite(p).all(-1)
        birds = np.broadcast_to(np.arange(p.shape[0])[:, None], ok.shape)[ok]
        item.setData(pos=p[ok], pen=[self._pens[b] for b in birds], brush=None)

    def _follow(self, frame: int) -> None:
        b = self.session.selected_bird
        if b is None or self.session.bbox is None:
            return
        box = self.session.bbox[self.camera, frame, b]
        if not np.isfinite(box).all():
            return
        x, y = cv_to_scene(box[:2])
        m = 0.25 * max(box[2], box[3])
        self.vb.setRange(QtCore.QRectF(x - m, y - m, box[2] + 2 * m, box[3] + 2 * m), padding=0)

    # ---------------------------------------------------------- handlers
    def _on_frame_changed(self, frame: int) -> None:
        if self.source is None:
            self._show(frame, None)
            return
        image = self.source.request(frame)
        if image is not None:
            self._show(frame, image)

    def _on_frame_ready(self, frame: int, image) -> None:
        if frame == self.session.playhead.frame:  # drop stale results
            self._show(frame, image)

    def _on_full_ready(self, frame: int, image) -> None:
        if frame == self.shown_frame and self.paused:
            self._set_image(image, full=True)

    def _on_failed(self, frame: int, message: str) -> None:
        self._title.setText(f"{self.cam.name}   frame {frame}: decode error: {message}")
        self._title.adjustSize()

    def _on_data_changed(self) -> None:
        if self.shown_frame >= 0:
            self._draw_overlays(self.shown_frame)

    def _on_selection_changed(self, _bird) -> None:
        if self.shown_frame >= 0:
            self._draw_overlays(self.shown_frame)  # the selected bird's skeleton is drawn thicker
            if self.follow:
                self._follow(self.shown_frame)
