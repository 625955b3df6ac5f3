"""VideoView: one camera's frame at the current frame, with per-bird overlays.

The scene is in original-image units of the ImageItem convention (see
:mod:`app.pixels`): decoded frames of any size (originals or proxies) are
stretched over ``image_rect(camera.size)``, and every overlay is placed with
``cv_to_scene``. Overlays are drawn from the session arrays of the frame whose
image is on screen, so image and overlays never disagree.

Overlay layers (:data:`pop3d.state.layers.LAYERS`; visibility in the session's
shared :class:`~pop3d.state.layers.Layers`, so one toggle hides a layer in every
view): ``keypoints`` (filled in the keypoint colour, ringed in the bird's),
``skeleton``, ``markers``, ``boxes``, ``ids`` (bird names placed by
:func:`pop3d.labels_layout.place_labels`: no label on another or on a box line),
``predictions`` (detector). Clicks and reprojections belong to the annotation
controller. Symbols and widths: :data:`app.overlay_style.STYLES`. Mouse: wheel
zooms, drag pans, double click asks to maximise. ``follow`` keeps the selected
bird's box in view (a zoomed crop that follows it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from pop3d.state.layers import layers_for

from .id_labels import box_rects, painted_rects, place_id_labels
from .pixels import cv_to_scene, image_rect, scene_to_cv
from .video_overlays import FrameOverlays

if TYPE_CHECKING:
    from pop3d.state.session import Session

    from .frame_source import FrameSource

__all__ = ["VideoView", "OVERLAYS"]

#: overlay names of the View menu, in menu order (every layer: pop3d.state.layers.LAYERS)
OVERLAYS = ("keypoints", "skeleton", "markers", "boxes", "predictions")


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
    overlays : FrameOverlays
        The per-bird overlay items (points, skeletons, boxes, ID labels).
    """

    shown = QtCore.Signal(int, int)  # camera, frame
    maximise_requested = QtCore.Signal(int)

    def __init__(self, session: Session, camera: int, source: FrameSource | None = None,
                 parent: QtWidgets.QWidget | None = None) -> None:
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
        self.layers = layers_for(session)
        self._title = QtWidgets.QLabel(self.cam.name or f"camera {camera + 1}", self)
        self._title.setStyleSheet("color: #e0e0e0; background: rgba(0, 0, 0, 140); padding: 1px 4px;")
        self._title.move(4, 4)
        self.vb = self.addViewBox(row=0, col=0, lockAspect=True, invertY=True, enableMenu=False)
        self.vb.setDefaultPadding(0.0)
        self.image_item = pg.ImageItem(axisOrder="row-major")
        self.vb.addItem(self.image_item)
        self._blank()
        self.overlays = FrameOverlays(self.vb, session, self.camera)
        self.vb.setRange(QtCore.QRectF(*image_rect(self.cam.size)), padding=0)
        session.playhead.frame_changed.connect(self._on_frame_changed)
        session.selection_changed.connect(self._on_selection_changed)
        session.data_changed.connect(self._on_data_changed)
        self.layers.changed.connect(self._on_layer_changed)
        if source is not None:
            source.frame_ready.connect(self._on_frame_ready)
            source.full_ready.connect(self._on_full_ready)
            source.failed.connect(self._on_failed)
        self.vb.sigRangeChanged.connect(lambda *_: self._on_range_changed())
        self._fit_timer = QtCore.QTimer(self)  # debounces resizes before re-decoding at the new size
        self._fit_timer.setSingleShot(True)
        self._fit_timer.setInterval(150)
        self._fit_timer.timeout.connect(self._fit_decode)
        self._on_frame_changed(session.playhead.frame)

    # ------------------------------------------------------------ public
    def set_overlay(self, name: str, visible: bool) -> None:
        """Show or hide one overlay layer in every view of the session (see :data:`pop3d.state.layers.LAYERS`)."""
        self.layers.set_visible(name, visible)

    @property
    def visible_overlays(self) -> dict[str, bool]:
        """{layer: shown} (a copy of the session's :class:`~pop3d.state.layers.Layers`)."""
        return self.layers.as_dict()

    def id_label_rects(self) -> dict[int, QtCore.QRectF]:
        """Widget rectangles where the ID labels now shown are painted, by bird index (tests, screenshots)."""
        self.vb.updateMatrix()
        return painted_rects(self, [it.label for it in self.overlays.birds])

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
        """Scene positions now drawn by an overlay scatter (``keypoints``, ``markers``, ``predictions``).

        Returns
        -------
        (N, 2) float64, scene px (subtract 0.5 for OpenCV px).
        """
        return self.overlays.points(name)

    def show_region(self, center_px: npt.ArrayLike, width_px: float) -> None:
        """Zoom to ``width_px`` image pixels around ``center_px`` (OpenCV px of the original image)."""
        x, y = cv_to_scene(np.asarray(center_px, float))
        h = width_px * self.cam.size[1] / self.cam.size[0]
        self.vb.setRange(QtCore.QRectF(x - width_px / 2, y - h / 2, width_px, h), padding=0)

    def add_overlay(self, item: QtWidgets.QGraphicsItem, z: float = 100.0) -> None:
        """Draw another tool's graphics item over the image (scene px, see :mod:`app.pixels`)."""
        item.setZValue(z)
        self.vb.addItem(item)

    def scene_to_px(self, scene_pos: QtCore.QPointF) -> np.ndarray:
        """A QGraphicsScene position (a mouse event's ``scenePos``) -> (2,) OpenCV px of the original image."""
        p = self.vb.mapSceneToView(scene_pos)
        return scene_to_cv(np.array([p.x(), p.y()]))

    def px_to_widget(self, xy_px: npt.ArrayLike) -> QtCore.QPointF:
        """(2,) OpenCV px of the original image -> position in this widget (hit tests, tests)."""
        x, y = cv_to_scene(np.asarray(xy_px, float))
        return QtCore.QPointF(self.mapFromScene(self.vb.mapViewToScene(QtCore.QPointF(x, y))))

    def set_source(self, source: FrameSource | None) -> None:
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
        self.layers.changed.disconnect(self._on_layer_changed)
        if self.source is not None:
            self.source.frame_ready.disconnect(self._on_frame_ready)
            self.source.full_ready.disconnect(self._on_full_ready)
            self.source.failed.disconnect(self._on_failed)

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:  # noqa: N802 (Qt override)
        self._fit_timer.stop()
        super().closeEvent(event)

    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:  # noqa: N802 (Qt override)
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

    def mouseDoubleClickEvent(self, event: QtGui.QMouseEvent) -> None:  # noqa: N802 (Qt override)
        self.maximise_requested.emit(self.camera)
        event.accept()

    # ---------------------------------------------------------- building
    def _blank(self) -> None:
        w, h = self.cam.size
        s = min(1.0, 480.0 / max(w, 1))
        img = np.full((max(2, int(h * s)), max(2, int(w * s)), 3), 40, np.uint8)
        self._set_image(img, full=False)
        self.image = None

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
        self.overlays.draw(frame, self.layers.as_dict())
        self._place_ids(frame)

    def _place_ids(self, frame: int | None = None) -> None:
        """Put each ID label next to its box, clear of other labels and of every box line (screen px)."""
        overlays = getattr(self, "overlays", None)  # None while the base class is being built
        if overlays is not None and overlays.birds:
            frame = self.shown_frame if frame is None else frame
            boxes = [overlays.box(b, frame) for b in range(len(overlays.birds))]
            place_id_labels(self, [it.label for it in overlays.birds], box_rects(self, boxes),
                            self.layers.visible("ids"))

    def _follow(self, frame: int) -> None:
        b = self.session.selected_bird
        if b is None or self.session.bbox is None:
            return
        box = self.overlays.box(b, frame)
        if box is None:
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

    def _on_range_changed(self) -> None:
        self._maybe_full()
        if getattr(self, "overlays", None) is not None:  # None while the overlays are being built
            self.overlays.scale_symbols(self.symbol_scale())
        self._place_ids()

    def symbol_scale(self) -> float:
        """Symbol size factor: screen px per image px, clamped to [0.5, 1.5].

        At the whole-frame view of a 960 px video in a 450 px view (0.47) symbols are
        half size, so they do not bury a bird a few pixels tall; zoomed in they grow.
        """
        (x0, x1), _ = self.vb.viewRange()
        return float(np.clip(self.vb.width() / max(x1 - x0, 1e-9), 0.5, 1.5))

    def _on_layer_changed(self, _name: str, _on: bool) -> None:
        if self.shown_frame >= 0:
            self._draw_overlays(self.shown_frame)

    def _on_selection_changed(self, _bird) -> None:
        if self.shown_frame >= 0:
            self._draw_overlays(self.shown_frame)  # the selected bird's skeleton is drawn thicker
            if self.follow:
                self._follow(self.shown_frame)
