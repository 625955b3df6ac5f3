"""AnnotationController: clicks and drags in the video views become undoable commands.

Mouse, in any video view in annotation mode (:attr:`AnnotationController.enabled`,
on while the Annotate dock is shown; otherwise a click only pans, as without the tools):

* left click (press and release within a few screen pixels): place the current
  keypoint of the session's selected bird at the clicked image pixel (``app.pixels``:
  scene px -> OpenCV px, at any zoom and on proxies, since the scene is in
  original-image units);
* left drag that starts on a click of the current bird: move it; only a preview
  while dragging, **one** command on release (so a drag is one undo step and
  a kill -9 during a drag loses only that drag);
* a drag that starts elsewhere pans the view as before.

Every edit goes through the document's journaled history
(:class:`pop3d.review.journal.JournaledHistory`). After each change the clicks
of the current frame are triangulated (:func:`pop3d.annotation.live.live_triangulation`);
the controller draws, in every view, the clicks (``+``, layer ``clicks``), the
reprojection of each triangulated keypoint (a ring, layer ``reprojections``) and the
residual (a line from click to reprojection, with the reprojections), in the
keypoints' display colours (:func:`app.colors.keypoint_colors`; symbols from
:data:`app.overlay_style.STYLES`), and gives the 3D points to the 3D panel (``set_live_points``), also
to a panel that is built later (the ``scene_ready`` signal).

The controller uses only the public methods of the views (``add_overlay``,
``scene_to_px``, ``px_to_widget``) and of the 3D panel (``set_live_points``).
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore

from pop3d.annotation.store import NOT_VISIBLE, SetPoint
from pop3d.annotation.live import LiveResult, update_live
from pop3d.state.layers import layers_for

from .colors import keypoint_colors
from .overlay_style import STYLES
from .pixels import cv_to_scene

__all__ = ["AnnotationController"]

_CLICK_TOL = 4.0  # screen px between press and release for a click
_GRAB_TOL = 9.0  # screen px from a click to start dragging it
_Ev = QtCore.QEvent.Type


class _ViewOverlay:
    """The overlay items the controller owns in one VideoView."""

    def __init__(self, view):
        ck, rp = STYLES["clicks"], STYLES["reprojections"]
        self.clicks = pg.ScatterPlotItem(symbol=ck.symbol, size=ck.size, pxMode=True)
        self.current = pg.ScatterPlotItem(symbol="o", size=19, pxMode=True, brush=None,
                                          pen=pg.mkPen(255, 255, 255, width=2))
        self.reproj = pg.ScatterPlotItem(symbol=rp.symbol, size=rp.size, pxMode=True, brush=None)
        self.residual = pg.PlotCurveItem(pen=pg.mkPen(255, 60, 60, width=1.0), connect="pairs")
        for z, it in enumerate((self.residual, self.reproj, self.clicks, self.current)):
            view.add_overlay(it, 100 + z)


class AnnotationController(QtCore.QObject):
    """Turns mouse gestures in a MainWindow's video views into annotation commands.

    Parameters
    ----------
    session : Session
        Its Playhead is the frame annotated, its selected bird the bird annotated.
    doc : pop3d.review.document.EditDocument
    views : list of VideoView
        One per camera.
    scene : ScenePanel or ScenePlaceholder
        The 3D panel now.
    scene_ready : Qt signal (object), optional
        Emits the final 3D panel when it is built later; the live points move to it.

    Signals
    -------
    live_changed(object)
        The :class:`~pop3d.annotation.live.LiveResult` of the current frame, after every change.
    selection_changed()
        Current bird, keypoint or camera changed.
    """

    live_changed = QtCore.Signal(object)
    selection_changed = QtCore.Signal()

    def __init__(self, session, doc, views, scene, scene_ready=None, parent=None) -> None:
        super().__init__(parent)
        self.session, self.doc, self.views, self.scene = session, doc, list(views), scene
        self.cameras = list(self.session.cameras)
        self.species = self.session.species
        self.enabled = False  # annotation mode: the tools turn it on with the Annotate dock
        self.keypoint = 0
        self.active_camera = 0
        self.live: LiveResult | None = None
        self._drag = None  # (camera, keypoint, old value, start screen pos)
        self._press = None  # (camera, screen pos)
        self._colors = keypoint_colors([k.rgb for k in self.species.keypoints])
        self.layers = layers_for(self.session)
        self._click_pens = [pg.mkPen(*c, width=STYLES["clicks"].width) for c in self._colors]
        self._reproj_pens = [pg.mkPen(*c, width=STYLES["reprojections"].width) for c in self._colors]
        self._overlays = [_ViewOverlay(v) for v in self.views]
        self._scenes = {}
        for v in self.views:
            gscene = v.scene()
            gscene.installEventFilter(self)
            self._scenes[gscene] = v
        if scene_ready is not None:
            scene_ready.connect(self.set_scene)
        doc.annotations.changed.connect(self._on_store_changed)
        self.session.playhead.frame_changed.connect(self._on_frame_changed)
        self.session.selection_changed.connect(self._on_bird_selected)
        self.layers.changed.connect(self._on_layer_changed)
        self.refresh()

    # ----------------------------------------------------------- selection
    @property
    def frame(self) -> int:
        """The current video frame (the session's Playhead)."""
        return self.session.playhead.frame

    @property
    def bird(self) -> int:
        """The bird annotated: the session's selected bird (the first when none is selected)."""
        b = self.session.selected_bird
        return 0 if b is None else int(b)

    def set_bird(self, bird: int) -> None:
        """Annotate bird ``bird`` (index, wrapping): selects it in the session, which every panel follows."""
        self.session.select_bird(int(bird) % len(self.session.birds))

    def set_scene(self, scene) -> None:
        """Show the live points in another 3D panel (the one built after the views)."""
        self.scene = scene
        self._draw_3d()

    def set_keypoint(self, k: int) -> None:
        """Annotate keypoint ``k`` (index in the species' annotation order)."""
        if 0 <= int(k) < len(self.species.keypoints):
            self.keypoint = int(k)
            self.selection_changed.emit()
            self.refresh()

    # -------------------------------------------------------------- edits
    def place(self, camera: int, xy_px, keypoint: int | None = None) -> None:
        """Click keypoint (default: the current one) of the current bird at ``xy_px`` (OpenCV px)."""
        k = self.keypoint if keypoint is None else int(keypoint)
        self.active_camera = int(camera)
        if self.session.selected_bird is None:  # the bird annotated is the one every panel shows selected
            self.session.select_bird(0)
        self.doc.edits.push(SetPoint(self.doc.annotations, camera, self.frame, self.bird, k,
                                     tuple(float(v) for v in xy_px)))

    def mark_not_visible(self, camera: int | None = None) -> None:
        """Mark the current keypoint 'not visible' in ``camera`` (default: the active one)."""
        cam = self.active_camera if camera is None else int(camera)
        self.doc.edits.push(SetPoint(self.doc.annotations, cam, self.frame, self.bird, self.keypoint,
                                     NOT_VISIBLE))

    def delete(self, camera: int | None = None) -> None:
        """Erase the current keypoint in ``camera`` (default: the active one), if annotated."""
        cam = self.active_camera if camera is None else int(camera)
        if self.doc.annotations.get(cam, self.frame, self.bird, self.keypoint) is not None:
            self.doc.edits.push(SetPoint(self.doc.annotations, cam, self.frame, self.bird, self.keypoint, None))

    def undo(self) -> bool:
        """Undo the last edit (any kind: clicks, verdicts, fixes)."""
        return self.doc.edits.undo()

    def redo(self) -> bool:
        """Redo the last undone edit."""
        return self.doc.edits.redo()

    # ------------------------------------------------------ mouse mapping
    def scene_pos_to_px(self, camera: int, scene_pos) -> np.ndarray:
        """A QGraphicsScene position in a view -> (2,) OpenCV px of the original image."""
        return self.views[camera].scene_to_px(scene_pos)

    def px_to_widget(self, camera: int, xy_px) -> QtCore.QPointF:
        """(2,) OpenCV px -> position in the view widget (for hit tests and tests)."""
        return self.views[camera].px_to_widget(xy_px)

    def eventFilter(self, obj, event):  # noqa: N802 (Qt override)
        view = self._scenes.get(obj)
        if view is None or not self.enabled:
            return False
        t = event.type()
        if t == _Ev.GraphicsSceneMousePress and event.button() == QtCore.Qt.MouseButton.LeftButton:
            return self._on_press(view.camera, event)
        if t == _Ev.GraphicsSceneMouseMove and self._drag is not None:
            self._preview(view.camera, event)
            return True
        if t == _Ev.GraphicsSceneMouseRelease and event.button() == QtCore.Qt.MouseButton.LeftButton:
            return self._on_release(view.camera, event)
        return False

    def _on_press(self, camera: int, event) -> bool:
        self.active_camera = camera
        screen = event.screenPos()
        self._press = (camera, QtCore.QPointF(screen))
        k = self._grab(camera, event.scenePos())
        if k is None:
            return False  # let the view pan
        old = self.doc.annotations.get(camera, self.frame, self.bird, k)
        self._drag = (camera, k, old)
        if k != self.keypoint:
            self.set_keypoint(k)
        return True

    def _on_release(self, camera: int, event) -> bool:
        press, self._press = self._press, None
        if self._drag is not None:
            cam, k, old = self._drag
            self._drag = None
            xy = self.scene_pos_to_px(cam, event.scenePos())
            if old is None or isinstance(old, str) or np.hypot(*(xy - np.asarray(old))) > 1e-9:
                self.place(cam, xy, keypoint=k)
            else:
                self.refresh()
            return True
        if press is None or press[0] != camera:
            return False
        d = QtCore.QPointF(event.screenPos()) - press[1]
        if np.hypot(d.x(), d.y()) <= _CLICK_TOL:
            self.place(camera, self.scene_pos_to_px(camera, event.scenePos()))
        return False

    def _grab(self, camera: int, scene_pos) -> int | None:
        """Keypoint of the current bird clicked within grab distance of ``scene_pos`` in ``camera``."""
        _, xy, _ = self.doc.annotations.arrays([self.frame])
        pts = xy[camera, 0, self.bird]  # (K, 2)
        ok = np.flatnonzero(np.isfinite(pts).all(-1))
        if not len(ok):
            return None
        here = self.views[camera].mapFromScene(scene_pos)
        best, best_d = None, _GRAB_TOL
        for k in ok:
            w = self.px_to_widget(camera, pts[k])
            d = float(np.hypot(w.x() - here.x(), w.y() - here.y()))
            if d <= best_d:
                best, best_d = int(k), d
        return best

    def _preview(self, camera: int, event) -> None:
        cam, k, _ = self._drag
        xy = cv_to_scene(self.scene_pos_to_px(cam, event.scenePos()))
        self._overlays[cam].current.setData(pos=xy[None], pen=pg.mkPen(255, 255, 0, width=2))

    # ------------------------------------------------------------ drawing
    def refresh(self) -> None:
        """Triangulate the current frame's clicks and redraw every overlay and the 3D points."""
        self.live = update_live(self.live, self.doc.annotations, self.frame, self.cameras)
        for c, ov in enumerate(self._overlays):
            self._draw_view(c, ov)
        self._draw_3d()
        self.live_changed.emit(self.live)

    def _draw_view(self, c: int, ov: _ViewOverlay) -> None:
        live = self.live
        clicks = cv_to_scene(live.clicks[c])  # (B, K, 2)
        ok = np.isfinite(clicks).all(-1) & self.layers.visible("clicks")
        kk = np.broadcast_to(np.arange(clicks.shape[1])[None], ok.shape)[ok]
        ov.clicks.setData(pos=clicks[ok], pen=[self._click_pens[k] for k in kk])
        cur = clicks[self.bird, self.keypoint]
        ov.current.setData(pos=cur[None] if ok[self.bird, self.keypoint] else np.zeros((0, 2)),
                           pen=pg.mkPen(255, 255, 255, width=2))
        rp = cv_to_scene(live.reprojected[c])
        okr = np.isfinite(rp).all(-1) & self.layers.visible("reprojections")
        kr = np.broadcast_to(np.arange(rp.shape[1])[None], okr.shape)[okr]
        ov.reproj.setData(pos=rp[okr], pen=[self._reproj_pens[k] for k in kr])
        both = ok & okr
        seg = np.stack([clicks[both], rp[both]], 1).reshape(-1, 2)
        ov.residual.setData(seg[:, 0], seg[:, 1], connect="pairs")

    def live_points_3d(self) -> tuple[np.ndarray, np.ndarray]:
        """What the 3D panel shows: (N, 3) world mm and (N, 3) uint8 RGB of the triangulated clicks."""
        pts = self.live.points.reshape(-1, 3)
        cols = np.tile(np.asarray(self._colors, np.uint8), (self.live.points.shape[0], 1))
        ok = np.isfinite(pts).all(-1)
        return pts[ok], cols[ok]

    def _draw_3d(self) -> None:
        if self.live is not None:
            self.scene.set_live_points(*self.live_points_3d())

    # ----------------------------------------------------------- handlers
    def _on_store_changed(self, _camera: int, frame: int) -> None:
        if frame == self.frame:
            self.refresh()

    def _on_frame_changed(self, _frame: int) -> None:
        self.refresh()

    def _on_layer_changed(self, name: str, _on: bool) -> None:
        if name in ("clicks", "reprojections"):
            for c, ov in enumerate(self._overlays):
                self._draw_view(c, ov)

    def _on_bird_selected(self, _bird) -> None:
        self.selection_changed.emit()
        self.refresh()

    def set_doc(self, doc) -> None:
        """Edit another document (a different workspace)."""
        self.doc.annotations.changed.disconnect(self._on_store_changed)
        self.doc = doc
        doc.annotations.changed.connect(self._on_store_changed)
        self.live = None
        self.refresh()

    def detach(self) -> None:
        """Disconnect from the document and the session (before the window closes)."""
        self.doc.annotations.changed.disconnect(self._on_store_changed)
        self.session.playhead.frame_changed.disconnect(self._on_frame_changed)
        self.session.selection_changed.disconnect(self._on_bird_selected)
        self.layers.changed.disconnect(self._on_layer_changed)
        for gscene in self._scenes:
            gscene.removeEventFilter(self)
