"""The static part of the 3D panel: the floor with its grid, and each camera's frustum and name.

VTK builders, no Qt. Besides the actors they return the points the view fit
(:func:`app.vtk_view_fit.fit_camera`) must keep inside the panel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from vtkmodules.vtkFiltersSources import vtkPlaneSource
from vtkmodules.vtkRenderingCore import (
    vtkActor,
    vtkBillboardTextActor3D,
    vtkPolyDataMapper,
)

from .colors import FLOOR, as_float
from .vtk_geometry import line_actor, polydata

__all__ = ["floor_actors", "frusta_actors", "Rig", "rig_actors"]

_FRUSTUM_RGB = (235, 220, 120)


def floor_actors(lo, hi, step: float = 500.0) -> tuple[list, np.ndarray]:
    """A floor plane with a ``step`` mm grid covering [lo, hi] (world mm, x and y), rounded out to the grid.

    Returns
    -------
    actors : list of vtkActor
    corners : (4, 3) float64, world mm, the floor's corners at z = 0
    """
    lo, hi = np.floor(np.asarray(lo) / step) * step, np.ceil(np.asarray(hi) / step) * step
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
    gm.SetInputData(polydata(p, np.arange(len(p)).reshape(-1, 2), cell_colors=np.full((len(seg), 3), 110, np.uint8)))
    corners = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    return [solid, grid], corners


def frusta_actors(cameras, depth: float) -> tuple[list, np.ndarray, np.ndarray]:
    """Each camera's frustum (``depth`` mm deep) and its name above it.

    Returns
    -------
    actors : list of vtkProp
    points : (5 C, 3) float64, world mm, camera centres and frustum corners
    anchors : (C, 3) float64, world mm, where each name is drawn (centred, text above)
    """
    out, pts, lines, anchors = [], [], [], []
    for cam in cameras:
        w, h = cam.size
        corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        c = cam.center
        base = len(pts)
        pts.extend([c, *(c + cam.rays(corners) * depth)])
        lines.extend([(base, base + i) for i in range(1, 5)])
        lines.extend([(base + i, base + 1 + i % 4) for i in range(1, 5)])
        anchor = c + np.array([0, 0, 0.15 * depth])
        label = vtkBillboardTextActor3D()
        label.SetInput(cam.name or "camera")
        label.SetPosition(*anchor)
        tp = label.GetTextProperty()
        tp.SetFontSize(16)
        tp.SetColor(0.95, 0.95, 0.8)
        tp.SetJustificationToCentered()
        tp.SetVerticalJustificationToBottom()
        out.append(label)
        anchors.append(anchor)
    if pts:
        actor, mapper = line_actor(2.0)
        mapper.SetInputData(polydata(np.array(pts), np.array(lines),
                                     cell_colors=np.full((len(lines), 3), _FRUSTUM_RGB, np.uint8)))
        out.append(actor)
    return out, np.array(pts, float).reshape(-1, 3), np.array(anchors, float).reshape(-1, 3)


@dataclass
class Rig:
    """The static scene of a session.

    Attributes
    ----------
    actors : list of vtkProp
        Floor, grid, frusta and camera names.
    arena : ((2,), (2,)) float64
        World mm (x, y) box holding every camera centre and every tracked point.
    fit_points : (N, 3) float64
        World mm that the view fit keeps inside the panel (floor and frustum corners, camera centres).
    label_points : (C, 3) float64
        World mm anchors of the camera names.
    """

    actors: list
    arena: tuple[np.ndarray, np.ndarray]
    fit_points: np.ndarray
    label_points: np.ndarray


def _xy_extent(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) min and max world mm over the (N, 3) points with every coordinate finite; NaN when none.

    Without copying the finite points out: 6.1 M points (36,000 frames x 10 birds) in 0.3-0.8 s
    instead of 1.2-1.8 s at load 18, on the GUI thread as the 3D panel is built."""
    ok = np.isfinite(pts).all(1)
    lo, hi = np.full(2, np.nan), np.full(2, np.nan)
    for k in range(2):
        v = np.where(ok, pts[:, k], np.nan)
        lo[k], hi[k] = np.fmin.reduce(v) if len(v) else np.nan, np.fmax.reduce(v) if len(v) else np.nan
    return lo, hi


def rig_actors(cameras, points3d) -> Rig:
    """The floor under the arena (cameras and points, ``points3d`` (..., 3) world mm, NaN missing) and the frusta."""
    centres = np.array([c.center for c in cameras]).reshape(-1, 3)
    box = [_xy_extent(centres), _xy_extent(np.asarray(points3d).reshape(-1, 3))]
    lo, hi = np.fmin(box[0][0], box[1][0]), np.fmax(box[0][1], box[1][1])  # fmin/fmax: NaN = none there
    if not np.isfinite(np.r_[lo, hi]).all():
        lo, hi = np.array([-2000.0] * 2), np.array([2000.0] * 2)
    floor, corners = floor_actors(lo, hi)
    frusta, frustum_points, label_points = frusta_actors(cameras, 0.12 * float(np.max(hi - lo)))
    return Rig(floor + frusta, (lo, hi), np.vstack([corners, frustum_points]), label_points)
