"""ScenePanel: the 3D scene in VTK (floor, camera frusta, birds), bound to the Playhead.

Static actors (floor, grid, frusta with names) are built once per session;
the dynamic ones (markers, keypoints, skeleton, rigid-body axes, trails, error
glyphs for flagged body parts, selection box) are refilled from the session's
arrays when the frame or the selection changes, followed by one ``Render()``.
Nothing renders on a timer. Multisampling is off (3-4x faster on software GL).

Keypoints are drawn unlit in their bird's identity colour, so a projected
keypoint lands on a pixel of exactly that colour (the tests rely on it).
Clicking a bird's point (without dragging) selects that bird everywhere.
"""

from __future__ import annotations

import time

import numpy as np
from PySide6 import QtCore, QtWidgets

import vtkmodules.qt

vtkmodules.qt.PyQtImpl = "PySide6"

import vtkmodules.vtkInteractionStyle  # noqa: E402,F401  (factory registration)
import vtkmodules.vtkRenderingFreeType  # noqa: E402,F401
import vtkmodules.vtkRenderingOpenGL2  # noqa: E402,F401
from vtkmodules.qt.QVTKRenderWindowInteractor import QVTKRenderWindowInteractor  # noqa: E402
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkPolyData  # noqa: E402
from vtkmodules.vtkFiltersSources import vtkPlaneSource  # noqa: E402
from vtkmodules.vtkInteractionStyle import vtkInteractorStyleTrackballCamera  # noqa: E402
from vtkmodules.vtkRenderingCore import (  # noqa: E402
    vtkActor, vtkBillboardTextActor3D, vtkPointPicker, vtkPolyDataMapper, vtkRenderer,
    vtkWindowToImageFilter)

from .colors import BACKGROUND, FLAG_COLOR, FLOOR, as_float, bird_color  # noqa: E402
from .vtk_geometry import box_edges, glyph_actor, line_actor, polydata  # noqa: E402

__all__ = ["ScenePanel"]

_AXIS_RGB = np.array([[230, 60, 60], [60, 200, 60], [70, 110, 255]], np.uint8)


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
        self._live_actor, self._live_mapper = glyph_actor(14.0)  # unlit: the keypoint colour exactly
        self._live_actor.SetVisibility(False)
        self._ren.AddActor(self._live_actor)
        self.live_points = np.zeros((0, 3))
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
        self._session = session
        self._build_static(session)
        session.playhead.frame_changed.connect(self._on_frame_changed)
        session.selection_changed.connect(self._on_selection_changed)
        session.data_changed.connect(self._on_data_changed)
        self._fill(session.playhead.frame)
        self._reset_camera(session)
        self.render_now()

    def set_live_points(self, points, colors) -> None:
        """Show the live triangulation of the clicks: (N, 3) world mm, (N, 3) uint8 RGB; renders soon (throttled)."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        if not len(points) and not len(self.live_points):
            return  # nothing shown before or now: no render (playback over unannotated frames)
        self.live_points = points
        self._live_mapper.SetInputData(polydata(points, colors=colors))
        self._live_actor.SetVisibility(bool(len(points)))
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
            self._session = None
        self._vtk.Finalize()

    def showEvent(self, event):  # noqa: N802 (Qt override)
        super().showEvent(event)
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
        self._static += self._floor(lo, hi)
        self._static += self._frusta(session.cameras, depth=0.12 * float(np.max(hi - lo)))
        for a in self._static:
            self._ren.AddViewProp(a)

    def _floor(self, lo, hi) -> list:
        step = 500.0
        lo, hi = np.floor(lo / step) * step, np.ceil(hi / step) * step
        plane = vtkPlaneSource()
        plane.SetOrigin(lo[0], lo[1], -1.0)
        plane.SetPoint1(hi[0], lo[1], -1.0)
        plane.SetPoint2(lo[0], hi[1], -1.0)
        m = vtkPolyDataMapper()
        m.SetInputConnection(plane.GetOutputPort())
        solid = vtkActor()
        solid.SetMapper(m)
        solid.GetProperty().SetColor(*as_float(FLOOR))
        solid.GetProperty().SetLighting(False)
        gx = np.arange(lo[0], hi[0] + 1, step)
        gy = np.arange(lo[1], hi[1] + 1, step)
        seg = [((x, lo[1], 0), (x, hi[1], 0)) for x in gx] + [((lo[0], y, 0), (hi[0], y, 0)) for y in gy]
        p = np.array(seg, float).reshape(-1, 3)
        grid, gm = line_actor(1.0)
        gm.SetInputData(polydata(p, np.arange(len(p)).reshape(-1, 2),
                                  cell_colors=np.full((len(seg), 3), 110, np.uint8)))
        return [solid, grid]

    def _frusta(self, cameras, depth: float) -> list:
        out = []
        pts, lines = [], []
        for cam in cameras:
            w, h = cam.size
            corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
            ray = cam.rays(corners)
            c = cam.center
            far = c + ray * depth
            base = len(pts)
            pts.extend([c, *far])
            lines.extend([(base, base + i) for i in range(1, 5)])
            lines.extend([(base + i, base + 1 + i % 4) for i in range(1, 5)])
            label = vtkBillboardTextActor3D()
            label.SetInput(cam.name or "camera")
            label.SetPosition(*(c + np.array([0, 0, 0.15 * depth])))
            label.GetTextProperty().SetFontSize(16)
            label.GetTextProperty().SetColor(0.95, 0.95, 0.8)
            out.append(label)
        if pts:
            actor, mapper = line_actor(2.0)
            mapper.SetInputData(polydata(np.array(pts), np.array(lines),
                                          cell_colors=np.full((len(lines), 3), (235, 220, 120), np.uint8)))
            out.append(actor)
        return out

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
        self._skel_mapper.SetInputData(self._skeleton(pts, cols))
        self._axes_mapper.SetInputData(self._axes(frame))
        self._trail_mapper.SetInputData(self._trail(frame, cols))
        self._err_mapper.SetInputData(polydata(self._flag_centres(frame)))
        self._sel_mapper.SetInputData(self._selection_box(pts))

    def _skeleton(self, pts, cols) -> vtkPolyData:
        nb, p = pts.shape[:2]
        e = self._session.species.skeleton_index  # (E, 2)
        flat = pts.reshape(-1, 3)
        idx = (np.arange(nb)[:, None, None] * p + e[None]).reshape(-1, 2)
        good = np.isfinite(flat[idx]).all(axis=(1, 2))
        edge_bird = np.repeat(np.arange(nb), len(e))[good]
        return polydata(flat, idx[good], cell_colors=cols[edge_bird])

    def _axes(self, frame: int) -> vtkPolyData:
        origin, rot = self._session.body_axes(frame)  # (B, NB, 3), (B, NB, 3, 3)
        o = origin.reshape(-1, 3)
        r = rot.reshape(-1, 3, 3)
        good = np.isfinite(o).all(1) & np.isfinite(r).all(axis=(1, 2))
        o, r = o[good], r[good]
        tips = o[:, None, :] + 60.0 * r.transpose(0, 2, 1)  # columns of R are the body axes
        pts = np.concatenate([o[:, None], tips], axis=1).reshape(-1, 3)
        base = np.arange(len(o))[:, None] * 4
        lines = np.stack([np.repeat(base, 3, 1), base + np.arange(1, 4)], -1).reshape(-1, 2)
        return polydata(pts, lines, cell_colors=np.tile(_AXIS_RGB, (len(o), 1)))

    def _trail(self, frame: int, cols) -> vtkPolyData:
        """Line segments joining each bird's keypoint centroid over the last ``trail`` frames."""
        s = self._session
        kp = s.points3d[max(0, frame - self.trail): frame + 1][:, :, ~s.species.point_is_marker]
        n, nb = kp.shape[:2]  # (N, B, K, 3)
        finite = np.isfinite(kp).all(-1, keepdims=True)
        count = finite.sum(2)
        centre = np.where(finite, kp, 0.0).sum(2) / np.maximum(count, 1)  # (N, B, 3)
        centre[count[..., 0] == 0] = np.nan
        flat = centre.transpose(1, 0, 2).reshape(-1, 3)  # bird-major
        a = (np.arange(nb)[:, None] * n + np.arange(max(n - 1, 0))[None]).ravel()
        good = np.isfinite(flat[a]).all(1) & np.isfinite(flat[a + 1]).all(1)
        a = a[good]
        return polydata(np.nan_to_num(flat), np.stack([a, a + 1], 1), cell_colors=cols[a // max(n, 1)])

    def _flag_centres(self, frame: int) -> np.ndarray:
        s = self._session
        fl = s.flags
        rows = np.flatnonzero(fl.frame == frame)
        out = []
        for r in rows:
            b, body = int(fl.bird[r]), int(fl.body[r])
            sel = s.species.point_body == body if body >= 0 else slice(None)
            pts = s.points3d[frame, b][sel]
            pts = pts[np.isfinite(pts).all(1)]
            if len(pts):
                out.append(pts.mean(0))
        return np.array(out, float).reshape(-1, 3)

    def _selection_box(self, pts) -> vtkPolyData:
        b = self._session.selected_bird
        sel = pts[b][np.isfinite(pts[b]).all(1)] if b is not None else np.zeros((0, 3))
        if not len(sel):
            return polydata(np.zeros((0, 3)))
        corners, edges = box_edges(sel.min(0) - 30, sel.max(0) + 30)
        return polydata(corners, edges, cell_colors=np.full((len(edges), 3), (255, 255, 120), np.uint8))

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

    def _on_data_changed(self) -> None:
        """Arrays or flags changed in place: redraw the current frame (camera kept)."""
        self._on_frame_changed(self._session.playhead.frame if self._session is not None else 0)

    def _on_selection_changed(self, _bird) -> None:
        if self._session is not None:
            self._fill(self._session.playhead.frame)
            self.render_now()

    def _on_press(self, iren, _event) -> None:
        self._press = iren.GetEventPosition()

    def _on_release(self, iren, _event) -> None:
        pos = iren.GetEventPosition()
        if self._press is None or self._session is None:
            return
        if abs(pos[0] - self._press[0]) + abs(pos[1] - self._press[1]) > 3:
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
