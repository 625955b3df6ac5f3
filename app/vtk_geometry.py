"""Small VTK builders for the 3D panel: polydata from numpy arrays, glyph and line actors.

No Qt here; the numpy arrays are copied into VTK (``deep=True``), so callers may reuse them.
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkRenderingCore import vtkActor, vtkGlyph3DMapper, vtkPolyDataMapper, vtkRenderer, vtkTextActor

__all__ = ["polydata", "glyph_actor", "line_actor", "box_edges", "skeleton_polydata", "axes_polydata",
           "trail_polydata", "selection_box_polydata", "vertex_polydata", "live_point_actor",
           "overlay_renderer", "hover_label"]


def polydata(points, lines=None, colors=None, cell_colors=None) -> vtkPolyData:
    """Build a vtkPolyData.

    Parameters
    ----------
    points : (N, 3) float64, world mm (finite)
    lines : (E, 2) int, optional
        Line segments as index pairs into ``points``.
    colors : (N, 3) uint8, optional
        Per-point RGB (direct scalars).
    cell_colors : (E, 3) uint8, optional
        Per-segment RGB.
    """
    pd = vtkPolyData()
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(points, np.float64).reshape(-1, 3), deep=True))
    pd.SetPoints(pts)
    if lines is not None and len(lines):
        lines = np.asarray(lines, np.int64).reshape(-1, 2)
        cells = vtkCellArray()
        offsets = np.arange(0, 2 * len(lines) + 1, 2, dtype=np.int64)
        cells.SetData(numpy_to_vtkIdTypeArray(offsets, deep=True),
                      numpy_to_vtkIdTypeArray(np.ascontiguousarray(lines.ravel()), deep=True))
        pd.SetLines(cells)
    for arr, target in ((colors, pd.GetPointData()), (cell_colors, pd.GetCellData())):
        if arr is not None and len(arr):
            v = numpy_to_vtk(np.ascontiguousarray(arr, np.uint8).reshape(-1, 3), deep=True)
            v.SetName("rgb")
            target.SetScalars(v)
    return pd


def vertex_polydata(points, colors) -> vtkPolyData:
    """Points with one vertex cell each (drawn as screen-sized points): (N, 3) world mm, (N, 3) uint8 RGB."""
    pd = polydata(points, colors=colors)
    n = len(np.asarray(points).reshape(-1, 3))
    verts = vtkCellArray()
    verts.SetData(numpy_to_vtkIdTypeArray(np.arange(n + 1, dtype=np.int64), deep=True),
                  numpy_to_vtkIdTypeArray(np.arange(n, dtype=np.int64), deep=True))
    pd.SetVerts(verts)
    return pd


def live_point_actor(size_px: float):
    """Unlit round points ``size_px`` pixels wide whatever the zoom (the point being clicked): (actor, mapper)."""
    mapper = vtkPolyDataMapper()
    mapper.SetScalarModeToUsePointData()
    mapper.SetColorModeToDirectScalars()
    actor = vtkActor()
    actor.SetMapper(mapper)
    prop = actor.GetProperty()
    prop.SetLighting(False)
    prop.SetPointSize(size_px)
    prop.SetRenderPointsAsSpheres(True)
    return actor, mapper


def overlay_renderer(render_window, under) -> vtkRenderer:
    """A renderer drawn on top of ``under`` (layer 1, same camera, not interactive), added to ``render_window``."""
    ren = vtkRenderer()
    ren.SetLayer(1)
    ren.InteractiveOff()
    ren.SetActiveCamera(under.GetActiveCamera())
    render_window.SetNumberOfLayers(2)
    render_window.AddRenderer(ren)
    return ren


def hover_label() -> vtkTextActor:
    """The hidden text actor that names the point under the mouse (light text on a dark box)."""
    text = vtkTextActor()
    prop = text.GetTextProperty()
    prop.SetFontSize(15)
    prop.SetColor(1.0, 1.0, 0.85)
    prop.SetBackgroundColor(0.0, 0.0, 0.0)
    prop.SetBackgroundOpacity(0.6)
    text.SetVisibility(False)
    return text


def glyph_actor(radius: float, lit: bool = False, wire: bool = False, opacity: float = 1.0):
    """A sphere glyph at every input point: (actor, vtkGlyph3DMapper).

    ``radius`` in mm; unlit glyphs show their point colour exactly; ``wire`` draws wireframes.
    """
    sphere = vtkSphereSource()
    sphere.SetRadius(radius)
    sphere.SetThetaResolution(12)
    sphere.SetPhiResolution(8)
    mapper = vtkGlyph3DMapper()
    mapper.SetSourceConnection(sphere.GetOutputPort())
    mapper.SetScalarModeToUsePointData()
    mapper.SetColorModeToDirectScalars()
    mapper.ScalingOff()
    actor = vtkActor()
    actor.SetMapper(mapper)
    prop = actor.GetProperty()
    prop.SetLighting(lit)
    prop.SetOpacity(opacity)
    if wire:
        prop.SetRepresentationToWireframe()
    return actor, mapper


def line_actor(width: float, opacity: float = 1.0):
    """Unlit lines coloured per segment: (actor, vtkPolyDataMapper); ``width`` in screen px."""
    mapper = vtkPolyDataMapper()
    mapper.SetScalarModeToUseCellData()
    mapper.SetColorModeToDirectScalars()
    actor = vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetLineWidth(width)
    actor.GetProperty().SetLighting(False)
    actor.GetProperty().SetOpacity(opacity)
    return actor, mapper


def box_edges(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Corners (8, 3) and edges (12, 2) of the axis-aligned box [lo, hi] (world mm)."""
    corners = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])],
                       float)
    edges = np.array([(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
                      (0, 4), (1, 5), (2, 6), (3, 7)])
    return corners, edges


def skeleton_polydata(pts, edges, cols) -> vtkPolyData:
    """Skeleton segments of every bird.

    Parameters
    ----------
    pts : (B, P, 3) float64, world mm, NaN = missing (segments with a NaN end are left out)
    edges : (E, 2) int, indices into P
    cols : (B, 3) uint8, one colour per bird
    """
    nb, p = pts.shape[:2]
    e = np.asarray(edges, np.intp).reshape(-1, 2)
    flat = pts.reshape(-1, 3)
    idx = (np.arange(nb)[:, None, None] * p + e[None]).reshape(-1, 2)
    good = np.isfinite(flat[idx]).all(axis=(1, 2))
    edge_bird = np.repeat(np.arange(nb), len(e))[good]
    return polydata(flat, idx[good], cell_colors=cols[edge_bird])


def axes_polydata(origin, rot, axis_rgb, length: float = 60.0) -> vtkPolyData:
    """Body axes: ``length`` mm segments along the columns of each rotation.

    Parameters
    ----------
    origin : (B, NB, 3) float64, world mm; rot : (B, NB, 3, 3); axis_rgb : (3, 3) uint8 (x, y, z)
    """
    o, r = origin.reshape(-1, 3), rot.reshape(-1, 3, 3)
    good = np.isfinite(o).all(1) & np.isfinite(r).all(axis=(1, 2))
    o, r = o[good], r[good]
    tips = o[:, None, :] + length * r.transpose(0, 2, 1)  # columns of R are the body axes
    pts = np.concatenate([o[:, None], tips], axis=1).reshape(-1, 3)
    base = np.arange(len(o))[:, None] * 4
    lines = np.stack([np.repeat(base, 3, 1), base + np.arange(1, 4)], -1).reshape(-1, 2)
    return polydata(pts, lines, cell_colors=np.tile(axis_rgb, (len(o), 1)))


def trail_polydata(kp, cols) -> vtkPolyData:
    """Segments joining each bird's keypoint centroid frame to frame.

    Parameters
    ----------
    kp : (N, B, K, 3) float64, world mm, the last N frames' keypoints (NaN = missing)
    cols : (B, 3) uint8
    """
    n, nb = kp.shape[:2]
    finite = np.isfinite(kp).all(-1, keepdims=True)
    count = finite.sum(2)
    centre = np.where(finite, kp, 0.0).sum(2) / np.maximum(count, 1)  # (N, B, 3)
    centre[count[..., 0] == 0] = np.nan
    flat = centre.transpose(1, 0, 2).reshape(-1, 3)  # bird-major
    a = (np.arange(nb)[:, None] * n + np.arange(max(n - 1, 0))[None]).ravel()
    good = np.isfinite(flat[a]).all(1) & np.isfinite(flat[a + 1]).all(1)
    a = a[good]
    return polydata(np.nan_to_num(flat), np.stack([a, a + 1], 1), cell_colors=cols[a // max(n, 1)])


def selection_box_polydata(pts, pad: float = 30.0) -> vtkPolyData:
    """A box ``pad`` mm around one bird's finite points (P, 3) world mm; empty without any."""
    sel = pts[np.isfinite(pts).all(1)]
    if not len(sel):
        return polydata(np.zeros((0, 3)))
    corners, edges = box_edges(sel.min(0) - pad, sel.max(0) + pad)
    return polydata(corners, edges, cell_colors=np.full((len(edges), 3), (255, 255, 120), np.uint8))
