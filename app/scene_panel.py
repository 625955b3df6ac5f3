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
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import vtkmodules.qt
from PySide6 import QtCore, QtGui, QtWidgets

vtkmodules.qt.PyQtImpl = "PySide6"

import vtkmodules.vtkInteractionStyle  # noqa: E402,F401  (factory registration)
import vtkmodules.vtkRenderingFreeType  # noqa: E402,F401
import vtkmodules.vtkRenderingOpenGL2  # noqa: E402,F401
from vtkmodules.qt.QVTKRenderWindowInteractor import QVTKRenderWindowInteractor  # noqa: E402
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkInteractionStyle import vtkInteractorStyleTrackballCamera  # noqa: E402
from vtkmodules.vtkRenderingCore import vtkRenderer, vtkRenderWindow, vtkWindowToImageFilter  # noqa: E402

from pop3d.state.layers import layers_for  # noqa: E402

from .colors import BACKGROUND, as_float  # noqa: E402
from .scene_actors import SceneActors  # noqa: E402
from .vtk_geometry import hover_label  # noqa: E402
from .vtk_rig import rig_actors  # noqa: E402
from .vtk_view_fit import fit_camera, focus_camera, overview_camera, project  # noqa: E402

if TYPE_CHECKING:
    from pop3d.state.session import Session

__all__ = ["ScenePanel", "FOCUS_KEY"]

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
    actors : SceneActors
        The per-frame actors (keypoints, markers, skeleton, ..., live points).
    focus_action : QAction
        "Centre 3D view on the selected bird" (:data:`FOCUS_KEY`).
    """

    rendered = QtCore.Signal(int)
    #: drawn by VTK outside Qt: a window grab pastes :meth:`grab_image` over it
    paints_outside_qt = True

    def __init__(self, session: Session | None = None, trail: int = 30,
                 parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.trail = int(trail)
        self.rendered_frame = -1
        self.min_interval_ms = 100.0  # at most 10 renders/s (software GL costs ~20 ms each)
        self._render_pending = False
        self._last_render = 0.0
        self._last_hover = 0.0
        self._session: Session | None = None
        self._press = None
        self._user_view = False  # the user moved the view: no refit on resize
        self._static: list = []
        self._arena = (np.array([-2000.0] * 2), np.array([2000.0] * 2))
        self._fit_points = np.zeros((0, 3))
        self._label_points = np.zeros((0, 3))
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
        self._watch_mouse(rw.GetInteractor())
        self._refit = QtCore.QTimer(self)  # owned by the panel: never fires after it is gone
        self._refit.setSingleShot(True)
        self._refit.setInterval(0)
        self._refit.timeout.connect(self._refit_now)
        self.actors = SceneActors(self._ren, rw)
        self.hover_text = hover_label()
        self._ren.AddViewProp(self.hover_text)
        self.focus_action = QtGui.QAction("Centre 3D view on the selected bird", self)
        self.focus_action.setShortcut(QtGui.QKeySequence(FOCUS_KEY))
        self.focus_action.setShortcutContext(QtCore.Qt.ShortcutContext.WindowShortcut)
        self.focus_action.triggered.connect(lambda _=False: self.focus_selected())
        self.addAction(self.focus_action)
        if session is not None:
            self.set_session(session)

    def _watch_mouse(self, iren) -> None:
        """Trackball rotation; clicks pick, moves hover, drags and wheel mark the view as the user's."""
        iren.SetInteractorStyle(vtkInteractorStyleTrackballCamera())
        iren.AddObserver("LeftButtonPressEvent", self._on_press, 1.0)
        iren.AddObserver("LeftButtonReleaseEvent", self._on_release, 1.0)
        iren.AddObserver("MouseMoveEvent", self._on_move, 1.0)
        iren.AddObserver("MouseWheelForwardEvent", self._on_user_view, 1.0)
        iren.AddObserver("MouseWheelBackwardEvent", self._on_user_view, 1.0)

    # ------------------------------------------------------------ public
    @property
    def render_window(self) -> vtkRenderWindow:
        """The vtkRenderWindow (for vtkWindowToImageFilter)."""
        return self._vtk.GetRenderWindow()

    @property
    def renderer(self) -> vtkRenderer:
        """The vtkRenderer of the scene."""
        return self._ren

    @property
    def live_points(self) -> np.ndarray:
        """(N, 3) float64 world mm: the live triangulation of the clicks now shown."""
        return self.actors.live_points

    def set_session(self, session: Session) -> None:
        """Build the scene of ``session`` and follow its Playhead and selection."""
        if self._session is not None:
            self._disconnect()
        self._session = session
        self._layers = layers_for(session)
        self._layers.changed.connect(self._on_layer_changed)
        self._on_layer_changed()
        self._build_static(session)
        session.playhead.frame_changed.connect(self._on_frame_changed)
        session.selection_changed.connect(self._on_selection_changed)
        session.data_changed.connect(self._on_data_changed)
        self.actors.fill(session, session.playhead.frame, self.trail)
        self._user_view = False
        self.fit_view()
        self.render_now()

    def _disconnect(self) -> None:
        s = self._session
        if s is None:
            return
        s.playhead.frame_changed.disconnect(self._on_frame_changed)
        s.selection_changed.disconnect(self._on_selection_changed)
        s.data_changed.disconnect(self._on_data_changed)
        self._layers.changed.disconnect(self._on_layer_changed)

    def fit_view(self) -> bool:
        """Fit the view to the arena, every camera, frustum and camera label (the view on open).

        Returns False while the panel has no size yet (it fits again when shown or resized).
        """
        w, h = self.render_window.GetSize()
        lo, hi = self._arena
        if self._session is None or w < 20 or h < 20 or not self.isVisible():
            if self._session is not None:
                overview_camera(self._ren, lo, hi)
            return False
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
        s = self._session
        hit = self.actors.point_at(x, y) if s is not None else None
        text = None if s is None or hit is None else f"{s.birds[hit[0]]}  {s.species.point_names[hit[1]]}"
        self.hover_text.SetVisibility(text is not None)
        if text is not None:
            self.hover_text.SetInput(text)
            self.hover_text.SetPosition(x + 12, y + 8)
        return text

    def pick(self, x: int, y: int) -> int | None:
        """Select the bird whose point is under display position (x, y from the bottom).

        Returns
        -------
        int or None
            The bird index picked (also set as the session's selection), or None.
        """
        hit = self.actors.point_at(x, y) if self._session is not None else None
        if self._session is None or hit is None:
            return None
        self._session.select_bird(hit[0])
        return hit[0]

    def set_live_points(self, points: npt.ArrayLike, colors: npt.ArrayLike) -> None:
        """Show the live triangulation of the clicks: (N, 3) world mm, (N, 3) uint8 RGB; renders soon (throttled)."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        if not len(points) and not len(self.live_points):
            return  # nothing shown before or now: no render (playback over unannotated frames)
        self.actors.set_live(points, colors, self._layers.visible("clicks") if self._session is not None else True)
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

    def world_to_pixel(self, points: npt.ArrayLike) -> np.ndarray:
        """Project world points through the VTK camera to panel pixels.

        Parameters
        ----------
        points : (N, 3) float64, world mm

        Returns
        -------
        (N, 2) float64, (column, row) in the image of :meth:`grab_image`.
        """
        xy = project(self._ren, points)
        xy[:, 1] = self.render_window.GetSize()[1] - 1 - xy[:, 1]
        return xy

    def finalize(self) -> None:
        """Disconnect from the session and release the render window."""
        if self._session is not None:
            self._disconnect()
            self._session = None
        self._vtk.Finalize()

    # ------------------------------------------------------- Qt overrides
    def closeEvent(self, event: QtGui.QCloseEvent) -> None:  # noqa: N802 (Qt override)
        self.finalize()
        super().closeEvent(event)

    def showEvent(self, event: QtGui.QShowEvent) -> None:  # noqa: N802 (Qt override)
        super().showEvent(event)
        if not self._user_view:
            self._refit.start()
        QtCore.QTimer.singleShot(0, self.render_now)

    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:  # noqa: N802 (Qt override)
        super().resizeEvent(event)
        if self._session is not None and not self._user_view:
            self._refit.start()

    # ------------------------------------------------------- static scene
    def _build_static(self, session) -> None:
        for a in self._static:
            self._ren.RemoveViewProp(a)
        rig = rig_actors(session.cameras, session.points3d)
        self._static, self._arena = rig.actors, rig.arena
        self._fit_points, self._label_points = rig.fit_points, rig.label_points
        for a in self._static:
            self._ren.AddViewProp(a)

    def _refit_now(self) -> None:
        if self._session is not None and not self._user_view and self.fit_view():
            self.render_now()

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
            self.actors.fill(self._session, self._session.playhead.frame, self.trail)
            self.render_now()

    def _on_layer_changed(self, *_) -> None:
        """The keypoints, markers, skeleton and clicks layers switch their 3D actors too."""
        self.actors.show_layers(self._layers)
        if self._session is not None and self.rendered_frame >= 0:
            self._on_data_changed()

    def _on_data_changed(self) -> None:
        """Arrays or flags changed in place: redraw the current frame (camera kept)."""
        self._on_frame_changed(self._session.playhead.frame if self._session is not None else 0)

    def _on_selection_changed(self, _bird) -> None:
        if self._session is not None:
            self.actors.fill(self._session, self._session.playhead.frame, self.trail)
            self.render_now()

    def _on_press(self, iren, _event) -> None:
        self._press = iren.GetEventPosition()

    def _on_user_view(self, *_) -> None:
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

    def _on_release(self, iren, _event) -> None:
        pos = iren.GetEventPosition()
        if self._press is None or self._session is None:
            return
        press, self._press = self._press, None
        if abs(pos[0] - press[0]) + abs(pos[1] - press[1]) > 3:
            self._user_view = True  # a drag rotated the view: keep it from now on (no refit on resize)
            return  # a drag (rotation), not a click
        self.pick(pos[0], pos[1])
