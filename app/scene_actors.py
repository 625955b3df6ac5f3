"""The dynamic part of the 3D panel: the actors refilled from the session at each frame.

Keypoints (unlit, in their bird's identity colour), markers, error glyphs on flagged
body parts, skeleton, rigid-body axes, trails, the selected bird's box and the live
triangulation of the clicks (on an overlay renderer, drawn over everything). VTK only,
no Qt: :class:`~app.scene_panel.ScenePanel` owns one and renders after :meth:`SceneActors.fill`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkRenderingCore import vtkActor, vtkPointPicker, vtkRenderer, vtkRenderWindow

from pop3d.state.flag_cursor import flag_centres
from pop3d.state.layers import Layers

from .colors import FLAG_COLOR, as_float, bird_color
from .vtk_geometry import (
    axes_polydata,
    glyph_actor,
    line_actor,
    live_point_actor,
    overlay_renderer,
    polydata,
    selection_box_polydata,
    skeleton_polydata,
    trail_polydata,
    vertex_polydata,
)

if TYPE_CHECKING:
    from pop3d.state.session import Session

__all__ = ["SceneActors", "LAYER_ACTORS"]

_AXIS_RGB = np.array([[230, 60, 60], [60, 200, 60], [70, 110, 255]], np.uint8)  # x, y, z body axes
#: the overlay layers (pop3d.state.layers) that switch a 3D actor too
LAYER_ACTORS = ("keypoints", "markers", "skeleton", "clicks")


class SceneActors:
    """The per-frame actors of one 3D panel, added to its renderer.

    Parameters
    ----------
    renderer : vtkRenderer
        The scene's renderer.
    render_window : vtkRenderWindow
        Gets a second, overlay layer for the live points.

    Attributes
    ----------
    actor : dict[str, vtkActor]
        ``keypoints``, ``markers``, ``flags`` (error glyphs), ``skeleton``, ``axes``, ``trail``,
        ``selection`` and ``clicks`` (the live points).
    live_points : (N, 3) float64
        World mm of the live points shown (N = 0: none).
    """

    def __init__(self, renderer: vtkRenderer, render_window: vtkRenderWindow) -> None:
        self.renderer = renderer
        self.actor: dict[str, vtkActor] = {}
        self._mapper: dict = {}
        for name, (actor, mapper) in (("keypoints", glyph_actor(11.0)), ("markers", glyph_actor(7.0, lit=True)),
                                      ("flags", glyph_actor(55.0, wire=True)), ("skeleton", line_actor(3.0)),
                                      ("axes", line_actor(2.0)), ("trail", line_actor(2.0, opacity=0.6)),
                                      ("selection", line_actor(2.0))):
            self.actor[name], self._mapper[name] = actor, mapper
            renderer.AddActor(actor)
        self.actor["flags"].GetProperty().SetColor(*as_float(FLAG_COLOR))
        self._mapper["flags"].ScalarVisibilityOff()
        self.actor["clicks"], self._mapper["clicks"] = live_point_actor(9.0)  # unlit: the keypoint colour exactly
        self.actor["clicks"].SetVisibility(False)
        # the point being clicked is drawn on top of everything (an overlay layer sharing the camera),
        # so the selection box and the bird's own glyphs never hide it
        self.live_renderer = overlay_renderer(render_window, renderer)
        self.live_renderer.AddActor(self.actor["clicks"])
        self.live_points = np.zeros((0, 3))
        self.picker = vtkPointPicker()
        self.picker.SetTolerance(0.01)
        self.picker.InitializePickList()
        self.picker.AddPickList(self.actor["keypoints"])
        self.picker.AddPickList(self.actor["markers"])
        self.picker.PickFromListOn()
        self._picked: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id(actor) -> (birds, points) per glyph

    def fill(self, session: Session, frame: int, trail: int) -> None:
        """Refill every actor from ``session`` at ``frame`` (``trail`` past frames in the trails)."""
        sp = session.species
        pts = session.points3d[frame]  # (B, P, 3)
        nb, p = pts.shape[:2]
        birds = np.repeat(np.arange(nb), p).reshape(nb, p)
        point = np.broadcast_to(np.arange(p)[None], (nb, p))
        cols = self.colors(nb)
        ok = np.isfinite(pts).all(-1)
        kp = ok & ~sp.point_is_marker[None]
        mk = ok & sp.point_is_marker[None]
        self._mapper["keypoints"].SetInputData(polydata(pts[kp], colors=cols[birds[kp]]))
        self._mapper["markers"].SetInputData(polydata(pts[mk], colors=np.full((mk.sum(), 3), 225, np.uint8)))
        # point ids of the pick list: keypoints then markers
        self._picked = {id(self.actor["keypoints"]): (birds[kp], point[kp]),
                        id(self.actor["markers"]): (birds[mk], point[mk])}
        self._mapper["skeleton"].SetInputData(skeleton_polydata(pts, sp.skeleton_index, cols))
        self._mapper["axes"].SetInputData(self.axes(session, frame))
        self._mapper["trail"].SetInputData(self.trail(session, frame, trail, cols))
        self._mapper["flags"].SetInputData(polydata(flag_centres(session, frame)))
        b = session.selected_bird
        self._mapper["selection"].SetInputData(selection_box_polydata(pts[b] if b is not None else np.zeros((0, 3))))

    @staticmethod
    def colors(n_birds: int) -> np.ndarray:
        """(B, 3) uint8 RGB identity colours of the birds."""
        return np.array([bird_color(b) for b in range(n_birds)], np.uint8).reshape(-1, 3)

    @staticmethod
    def axes(session: Session, frame: int) -> vtkPolyData:
        """Each rigid body's x, y, z axes at ``frame`` (red, green, blue segments)."""
        return axes_polydata(*session.body_axes(frame), _AXIS_RGB)

    @staticmethod
    def trail(session: Session, frame: int, length: int, cols: np.ndarray) -> vtkPolyData:
        """Line segments joining each bird's keypoint centroid over the last ``length`` frames."""
        kp = ~session.species.point_is_marker
        return trail_polydata(session.points3d[max(0, frame - length): frame + 1][:, :, kp], cols)

    def set_live(self, points: npt.ArrayLike, colors: npt.ArrayLike, shown: bool) -> None:
        """Show the live points: (N, 3) world mm, (N, 3) uint8 RGB (``shown``: the clicks layer is on)."""
        self.live_points = np.asarray(points, np.float64).reshape(-1, 3)
        self._mapper["clicks"].SetInputData(vertex_polydata(self.live_points, colors))
        self.actor["clicks"].SetVisibility(bool(len(self.live_points)) and shown)

    def show_layers(self, layers: Layers) -> None:
        """Switch the actors of :data:`LAYER_ACTORS` as the session's layers say (clicks: only with live points)."""
        for name in LAYER_ACTORS:
            on = layers.visible(name)
            self.actor[name].SetVisibility(on and (name != "clicks" or bool(len(self.live_points))))

    def point_at(self, x: int, y: int) -> tuple[int, int] | None:
        """(bird, point) index of the keypoint or marker at display position (x, y from the bottom), or None."""
        if not self.picker.Pick(x, y, 0, self.renderer):
            return None
        actor, pid = self.picker.GetActor(), self.picker.GetPointId()
        hit = self._picked.get(id(actor)) if actor is not None else None
        if hit is None or not 0 <= pid < len(hit[0]):
            return None
        return int(hit[0][pid]), int(hit[1][pid])  # the point picker returns the glyph's input point
