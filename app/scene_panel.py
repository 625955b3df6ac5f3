"""ScenePanel: the 3D scene in VTK (floor, camera frusta, birds), bound to the Playhead.

Static actors (floor, grid, frusta with names) are built once per session;
the dynamic ones (markers, keypoints, skeleton, rigid-body axes, trails, error
glyphs for flagged body parts, selection box) are refilled from the session's
arrays when the frame or the selection changes, followed by one ``Render()``.
Nothing renders on a timer. Multisampling is off (3-4x faster on software GL).

On open the view is fitted to the arena, every camera, frustum and camera label
(:meth:`ScenePanel.fit_view`, refitted on resize until the user moves the view);
:meth:`ScenePanel.focus_selected` (key C, :attr:`ScenePanel.focus_action`) brings the
selected bird to the centre, close up. Hovering a keypoint names it (bird and
keypoint, :meth:`ScenePanel.hover`).

Keypoints are drawn unlit in their bird's identity colour, so a projected
keypoint lands on a pixel of exactly that colour (the tests rely on it).
Clicking a bird's point (without dragging) selects that bird everywhere.
"""

from __future__ import annotations

import time

import numpy as np
import vtkmodules.qt
from PySide6 import QtCore, QtGui, QtWidgets

vtkmodules.qt.PyQtImpl = "PySide6"

import vtkmodules.vtkInteractionStyle  # noqa: E402,F401  (factory registration)
import vtkmodules.vtkRenderingFreeType  # noqa: E402,F401
import vtkmodules.vtkRenderingOpenGL2  # noqa: E402,F401
from vtkmodules.qt.QVTKRenderWindowInteractor import QVTKRenderWindowInteractor  # noqa: E402
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkPolyData  # noqa: E402
from vtkmodules.vtkInteractionStyle import vtkInteractorStyleTrackballCamera  # noqa: E402
from vtkmodules.vtkRenderingCore import (  # noqa: E402
    vtkPointPicker,
    vtkRenderer,
    vtkWindowToImageFilter,
)

from pop3d.state.flag_cursor import flag_centres  # noqa: E402
from pop3d.state.layers import layers_for  # noqa: E402

from .colors import BACKGROUND, FLAG_COLOR, as_float, bird_color  # noqa: E402
from .vtk_geometry import (  # noqa: E402
    axes_polydata,
    glyph_actor,
    line_actor,
    polydata,
    hover_label,
    live_point_actor,
    overlay_renderer,
    selection_box_polydata,
    vertex_polydata,
    skeleton_polydata,
    trail_polydata,
)
from .vtk_rig import floor_actors, frusta_actors  # noqa: E402
from .vtk_view_fit import fit_camera, focus_camera  # noqa: E402

__all__ = ["ScenePanel", "FOCUS_KEY"]

_AXIS_RGB = np.array([[230, 60, 60], [60, 200, 60], [70, 110, 255]], np.uint8)  # x, y, z body axes
#: shortcut of "centre the 3D view on the selected bird"
FOCUS_KEY = "C"
_HOVER_MS = 40.0  # at most one hover pick per this many ms


class ScenePanel(QtWidgets.QWidget):
    """VTK view of a session's 3D scene at the current frame.

    Parameters
    ----------
    session : Session, optional
    trail : int
        Number of past frames drawn as each bird's trail.
    parent : QWidget, optional

    Attributes
    ----------
    rendered_frame : int
        Frame of the last completed ``Render()`` (-1 before the first).
    min_interval_ms : float
        Renders are at least this far apart; frame changes in between are coalesced
        (during playback the panel lags, the last frame always renders).
    """

    rendered = QtCore.Signal(int)
    #: drawn by VTK outside Qt: a window grab pastes :meth:`grab_image` over it
    paints_outside_qt = True

    def __init__(self, session=None, trail: int = 30, parent=None) -> None:
        super().__init__(parent)
        self.trail = int(trail)
        self.rendered_frame = -1
        self.min_interval_ms = 100.0  # at most 10 renders/s (software GL costs ~20 ms each)
        self._render_pending = False
        self._last_render = 0.0
        self._session = None
        self._pick_birds: dict[int, np.ndarray] = {}
        self._press = None
        self._vtk = QVTKRenderWindowInteractor(self)
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self._vtk)
        self.setMinimumSize(200, 150)
        rw = self._vtk.GetRenderWindow()
        rw.SetMultiSamples(0)
        self._ren = vtkRenderer()
        self._ren.SetBackground(*as_float(BACKGROUND))
        rw.AddRenderer(self._ren)
        iren = rw.GetInteractor()
        iren.SetInteractorStyle(vtkInteractorStyleTrackballCamera())
        iren.AddObserver("LeftButtonPressEvent", self._on_press, 1.0)
        iren.AddObserver("LeftButtonReleaseEvent", self._on_release, 1.0)
        iren.AddObserver("MouseMoveEvent", self._on_move, 1.0)
        iren.AddObserver("MouseWheelForwardEvent", self._on_user_view, 1.0)
        iren.AddObserver("MouseWheelBackwardEvent", self._on_user_view, 1.0)
        self._user_view = False  # the user moved the view: no refit on resize
        self._refit = QtCore.QTimer(self)  # owned by the panel: never fires after it is gone
        self._refit.setSingleShot(True)
        self._refit.setInterval(0)
        self._refit.timeout.connect(self._refit_now)
        self._last_hover = 0.0
        self._fit_points = np.zeros((0, 3))
        self._label_points = np.zeros((0, 3))
        self._picker = vtkPointPicker()
        self._picker.SetTolerance(0.01)
        self._static: list = []
        self._kp_actor, self._kp_mapper = glyph_actor(11.0)
        self._mk_actor, self._mk_mapper = glyph_actor(7.0, lit=True)
        self._err_actor, self._err_mapper = glyph_actor(55.0, wire=True)
        self._err_actor.GetProperty().SetColor(*as_float(FLAG_COLOR))
        self._err_mapper.ScalarVisibilityOff()
        self._skel_actor, self._skel_mapper = line_actor(3.0)
        self._axes_actor, self._axes_mapper = line_actor(2.0)
        self._trail_actor, self._trail_mapper = line_actor(2.0, opacity=0.6)
        self._sel_actor, self._sel_mapper = line_actor(2.0)
        for a in (self._kp_actor, self._mk_actor, self._err_actor, self._skel_actor,
                  self._axes_actor, self._trail_actor, self._sel_actor):
            self._ren.AddActor(a)
        self._picker.InitializePickList()
        self._picker.AddPickList(self._kp_actor)
        self._picker.AddPickList(self._mk_actor)
        self._picker.PickFromListOn()
        self._live_actor, self._live_mapper = live_point_actor(9.0)  # unlit: the keypoint colour exactly
        self._live_actor.SetVisibility(False)
        # the point being clicked is drawn on top of everything (an overlay layer sharing the camera),
        # so the selection box and the bird's own glyphs never hide it
        self._live_ren = overlay_renderer(rw, self._ren)
        self._live_ren.AddActor(self._live_actor)
        self.live_points = np.zeros((0, 3))
        self.hover_text = hover_label()
        self._ren.AddViewProp(self.hover_text)
        self.focus_action = QtGui.QAction("Centre 3D view on the selected bird", self)
        self.focus_action.setShortcut(QtGui.QKeySequence(FOCUS_KEY))
        self.focus_action.setShortcutContext(QtCore.Qt.ShortcutContext.WindowShortcut)
        self.focus_action.triggered.connect(lambda _=False: self.focus_selected())
        self.addAction(self.focus_action)
        if session is not None:
            self.set_session(session)

    # ------------------------------------------------------------ public
    @property
    def render_window(self):
        """The vtkRenderWindow (for vtkWindowToImageFilter)."""
        return self._vtk.GetRenderWindow()

    @property
    def renderer(self):
        """The vtkRenderer of the scene."""
        return self._ren

    def set_session(self, session) -> None:
        """Build the scene of ``session`` and follow its Playhead and selection."""
        if self._session is not None:
            self._session.playhead.frame_changed.disconnect(self._on_frame_changed)
            self._session.selection_changed.disconnect(self._on_selection_changed)
            self._session.data_changed.disconnect(self._on_data_changed)
            self._layers.changed.disconnect(self._on_layer_changed)
        self._session = session
        self._layers = layers_for(session)
        self._layers.changed.connect(self._on_layer_changed)
        self._on_layer_changed()
        self._build_static(session)
        session.playhead.frame_changed.connect(self._on_frame_changed)
        session.selection_changed.connect(self._on_selection_changed)
        session.data_changed.connect(self._on_data_changed)
        self._fill(session.playhead.frame)
        self._user_view = False
        self.fit_view()
        self.render_now()

    def fit_view(self) -> bool:
        """Fit the view to the arena, every camera, frustum and camera label (the view on open).

        Returns False while the panel has no size yet (it fits again when shown or resized).
        """
        w, h = self.render_window.GetSize()
        if self._session is None or w < 20 or h < 20 or not self.isVisible():
            self._reset_camera(self._session) if self._session is not None else None
            return False
        lo, hi = self._arena
        fit_camera(self._ren, self._fit_points, self._label_points, (lo + hi) / 2)
        return True

    def focus_selected(self) -> bool:
        """Centre the view on the selected bird, close up (direction kept); renders.

        Returns
        -------
        bool
            False when no bird is selected or it has no point at this frame.
        """
        s = self._session
        if s is None or s.selected_bird is None:
            return False
        pts = s.points3d[s.playhead.frame, s.selected_bird]
        pts = pts[np.isfinite(pts).all(1)]
        if not len(pts):
            return False
        focus_camera(self._ren, pts)
        self._user_view = True
        self.render_now()
        return True

    def hover(self, x: int, y: int) -> str | None:
        """Name the keypoint under display position (x, y from the bottom) next to it, or hide the name.

        Returns
        -------
        str or None
            ``"<bird>  <keypoint>"`` shown, or None.
        """
        text = None
        if self._session is not None and self._picker.Pick(x, y, 0, self._ren):
            hit = self._pick_points.get(id(self._picker.GetActor()))
            pid = self._picker.GetPointId()
            if hit is not None and 0 <= pid < len(hit[0]):
                b, p = int(hit[0][pid]), int(hit[1][pid])
                text = f"{self._session.birds[b]}  {self._session.species.point_names[p]}"
        self.hover_text.SetVisibility(text is not None)
        if text is not None:
            self.hover_text.SetInput(text)
            self.hover_text.SetPosition(x + 12, y + 8)
        return text

    def set_live_points(self, points, colors) -> None:
        """Show the live triangulation of the clicks: (N, 3) world mm, (N, 3) uint8 RGB; renders soon (throttled)."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        if not len(points) and not len(self.live_points):
            return  # nothing shown before or now: no render (playback over unannotated frames)
        self.live_points = points
        self._live_mapper.SetInputData(vertex_polydata(points, colors))
        self._live_actor.SetVisibility(bool(len(points)) and self._layers.visible("clicks")
                                       if self._session is not None else bool(len(points)))
        self._on_data_changed()  # one coalesced render, after the 2D paint, at most every min_interval_ms

    def shows_frame(self, frame: int) -> bool:
        """True when the last render was of ``frame``."""
        return self.rendered_frame == frame

    def render_now(self) -> None:
        """Render the scene once (when the widget is shown)."""
        if self._session is None or not self.isVisible():
            return
        self.render_window.Render()
        self.rendered_frame = self._session.playhead.frame
        self.rendered.emit(self.rendered_frame)

    def grab_image(self) -> np.ndarray:
        """The rendered panel read back through vtkWindowToImageFilter.

        Returns
        -------
        (H, W, 3) uint8 RGB, row 0 at the top.
        """
        f = vtkWindowToImageFilter()
        f.SetInput(self.render_window)
        f.ReadFrontBufferOff()
        f.SetInputBufferTypeToRGB()
        f.Update()
        img = f.GetOutput()
        w, h, _ = img.GetDimensions()
        arr = vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3]
        return np.ascontiguousarray(arr[::-1])

    def world_to_pixel(self, points) -> np.ndarray:
        """Project world points through the VTK camera to panel pixels.

        Parameters
        ----------
        points : (N, 3) float64, world mm

        Returns
        -------
        (N, 2) float64, (column, row) in the image of :meth:`grab_image`.
        """
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        h = self.render_window.GetSize()[1]
        out = np.empty((len(pts), 2))
        for i, p in enumerate(pts):
            self._ren.SetWorldPoint(*p, 1.0)
            self._ren.WorldToDisplay()
            x, y, _ = self._ren.GetDisplayPoint()
            out[i] = x, h - 1 - y
        return out

    def closeEvent(self, event):  # noqa: N802 (Qt override)
        self.finalize()
        super().closeEvent(event)

    def finalize(self) -> None:
        """Disconnect from the session and release the render window."""
        if self._session is not None:
            self._session.playhead.frame_changed.disconnect(self._on_frame_changed)
            self._session.selection_changed.disconnect(self._on_selection_changed)
            self._session.data_changed.disconnect(self._on_data_changed)
            self._layers.changed.disconnect(self._on_layer_changed)
            self._session = None
        self._vtk.Finalize()

    def showEvent(self, event):  # noqa: N802 (Qt override)
        super().showEvent(event)
        if not self._user_view:
            self._refit.start()
        QtCore.QTimer.singleShot(0, self.render_now)

    # ------------------------------------------------------- static scene
    def _build_static(self, session) -> None:
        for a in self._static:
            self._ren.RemoveViewProp(a)
        self._static = []
        centres = np.array([c.center for c in session.cameras]).reshape(-1, 3)
        pts = session.points3d.reshape(-1, 3)
        xy = np.vstack([centres[:, :2], pts[np.isfinite(pts).all(1), :2]]) if len(centres) else \
            pts[np.isfinite(pts).all(1), :2]
        lo, hi = (xy.min(0), xy.max(0)) if len(xy) else (np.array([-2000.0] * 2), np.array([2000.0] * 2))
        self._arena = (lo, hi)
        floor, corners = floor_actors(lo, hi)
        frusta, frustum_points, self._label_points = frusta_actors(session.cameras, 0.12 * float(np.max(hi - lo)))
        self._static += floor + frusta
        self._fit_points = np.vstack([corners, frustum_points])
        for a in self._static:
            self._ren.AddViewProp(a)

    def _reset_camera(self, session) -> None:
        """Look at the arena from above one long side, the floor filling the panel."""
        lo, hi = self._arena
        centre = np.array([*(lo + hi) / 2, 0.0])
        span = float(np.max(hi - lo))
        cam = self._ren.GetActiveCamera()
        cam.SetFocalPoint(*centre)
        cam.SetPosition(*(centre + np.array([0.2 * span, -0.9 * span, 0.75 * span])))
        cam.SetViewUp(0, 0, 1)
        self._ren.ResetCamera(lo[0], hi[0], lo[1], hi[1], 0.0, 0.1 * span)
        cam.Zoom(1.35)
        self._ren.ResetCameraClippingRange()

    # ------------------------------------------------------ dynamic scene
    def _fill(self, frame: int) -> None:
        s = self._session
        sp = s.species
        pts = s.points3d[frame]  # (B, P, 3)
        nb, p = pts.shape[:2]
        birds = np.repeat(np.arange(nb), p).reshape(nb, p)
        cols = np.array([bird_color(b) for b in range(nb)], np.uint8).reshape(-1, 3)
        ok = np.isfinite(pts).all(-1)
        kp = ok & ~sp.point_is_marker[None]
        mk = ok & sp.point_is_marker[None]
        self._kp_mapper.SetInputData(polydata(pts[kp], colors=cols[birds[kp]]))
        self._mk_mapper.SetInputData(polydata(pts[mk], colors=np.full((mk.sum(), 3), 225, np.uint8)))
        # point ids of the pick list: keypoints then markers
        self._pick_birds = {id(self._kp_actor): birds[kp], id(self._mk_actor): birds[mk]}
        point = np.broadcast_to(np.arange(p)[None], (nb, p))
        self._pick_points = {id(self._kp_actor): (birds[kp], point[kp]), id(self._mk_actor): (birds[mk], point[mk])}
        self._skel_mapper.SetInputData(self._skeleton(pts, cols))
        self._axes_mapper.SetInputData(self._axes(frame))
        self._trail_mapper.SetInputData(self._trail(frame, cols))
        self._err_mapper.SetInputData(polydata(flag_centres(self._session, frame)))
        self._sel_mapper.SetInputData(self._selection_box(pts))

    def _skeleton(self, pts, cols) -> vtkPolyData:
        return skeleton_polydata(pts, self._session.species.skeleton_index, cols)

    def _axes(self, frame: int) -> vtkPolyData:
        return axes_polydata(*self._session.body_axes(frame), _AXIS_RGB)

    def _trail(self, frame: int, cols) -> vtkPolyData:
        """Line segments joining each bird's keypoint centroid over the last ``trail`` frames."""
        s = self._session
        return trail_polydata(s.points3d[max(0, frame - self.trail): frame + 1][:, :, ~s.species.point_is_marker],
                              cols)

    def _selection_box(self, pts) -> vtkPolyData:
        b = self._session.selected_bird
        return selection_box_polydata(pts[b] if b is not None else np.zeros((0, 3)))

    # ---------------------------------------------------------- handlers
    def _on_frame_changed(self, frame: int) -> None:
        # Render after the pending paints (the video views first), coalesced, and at most once
        # per ``min_interval_ms`` (during playback the panel lags; the last frame always renders).
        if not self._render_pending:
            self._render_pending = True
            wait = self.min_interval_ms - (time.perf_counter() - self._last_render) * 1e3
            QtCore.QTimer.singleShot(max(0, int(wait)), self._deferred_render)

    def _deferred_render(self) -> None:
        self._render_pending = False
        self._last_render = time.perf_counter()
        # let the video views paint the new frame first (the 3D panel may lag, they may not)
        QtCore.QCoreApplication.sendPostedEvents()
        if self._session is not None:
            self._fill(self._session.playhead.frame)
            self.render_now()

    def _on_layer_changed(self, *_) -> None:
        """The keypoints, markers and skeleton layers switch their 3D actors too."""
        for name, actor in (("keypoints", self._kp_actor), ("markers", self._mk_actor),
                            ("skeleton", self._skel_actor), ("clicks", self._live_actor)):
            on = self._layers.visible(name)
            actor.SetVisibility(on and (name != "clicks" or bool(len(self.live_points))))
        if self._session is not None and self.rendered_frame >= 0:
            self._on_data_changed()

    def _on_data_changed(self) -> None:
        """Arrays or flags changed in place: redraw the current frame (camera kept)."""
        self._on_frame_changed(self._session.playhead.frame if self._session is not None else 0)

    def _on_selection_changed(self, _bird) -> None:
        if self._session is not None:
            self._fill(self._session.playhead.frame)
            self.render_now()

    def _on_press(self, iren, _event) -> None:
        self._press = iren.GetEventPosition()

    def _on_user_view(self, *_):
        self._user_view = True

    def _on_move(self, iren, _event) -> None:
        if self._press is not None:  # rotating
            return
        now = time.perf_counter()
        if (now - self._last_hover) * 1e3 < _HOVER_MS:
            return
        self._last_hover = now
        was = self.hover_text.GetVisibility()
        if self.hover(*iren.GetEventPosition()) is not None or was:
            self.render_window.Render()

    def resizeEvent(self, event):  # noqa: N802 (Qt override)
        super().resizeEvent(event)
        if self._session is not None and not self._user_view:
            self._refit.start()

    def _refit_now(self) -> None:
        if self._session is not None and not self._user_view and self.fit_view():
            self.render_now()

    def _on_release(self, iren, _event) -> None:
        pos = iren.GetEventPosition()
        if self._press is None or self._session is None:
            return
        press, self._press = self._press, None
        if abs(pos[0] - press[0]) + abs(pos[1] - press[1]) > 3:
            self._user_view = True  # a drag rotated the view: keep it from now on (no refit on resize)
            return  # a drag (rotation), not a click
        self.pick(pos[0], pos[1])

    def pick(self, x: int, y: int) -> int | None:
        """Select the bird whose point is under display position (x, y from the bottom).

        Returns
        -------
        int or None
            The bird index picked (also set as the session's selection), or None.
        """
        if not self._picker.Pick(x, y, 0, self._ren):
            return None
        actor, pid = self._picker.GetActor(), self._picker.GetPointId()
        birds = self._pick_birds.get(id(actor)) if actor is not None else None
        if birds is None or pid < 0:
            return None
        if pid >= len(birds):
            return None
        bird = int(birds[pid])  # the point picker returns the glyph's input point
        self._session.select_bird(bird)
        return bird
