"""Small VTK builders for the 3D panel: polydata from numpy arrays, glyph and line actors.

No Qt here; the numpy arrays are copied into VTK (``deep=True``), so callers may reuse them.
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkRenderingCore import vtkActor, vtkGlyph3DMapper, vtkPolyDataMapper

__all__ = ["polydata", "glyph_actor", "line_actor", "box_edges"]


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
