"""Where the 3D panel's VTK camera looks from: a tight fit of the whole rig, or a close-up of one bird.

``vtkRenderer.ResetCamera`` fits a bounding *sphere*, which leaves the arena small
and can still clip frusta seen at an angle. :func:`fit_camera` instead projects
the points that must be seen (floor corners, camera centres, frustum corners,
camera-label anchors) and moves the camera until their on-screen box fills the
panel with a margin, a few fixed-point steps. No Qt here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["project", "fit_camera", "focus_camera", "overview_camera"]

_MARGIN = 0.05  # share of the panel kept free on each side
_LABEL_PX = (34.0, 22.0)  # half width and height above the anchor of a camera label, px


def project(renderer, points) -> np.ndarray:
    """(N, 3) world mm -> (N, 2) display px (x right, y up from the bottom) through the renderer's camera."""
    out = np.empty((len(points), 2))
    for i, p in enumerate(np.asarray(points, float).reshape(-1, 3)):
        renderer.SetWorldPoint(*p, 1.0)
        renderer.WorldToDisplay()
        out[i] = renderer.GetDisplayPoint()[:2]
    return out


def _extent(renderer, points, labels) -> np.ndarray:
    """(x0, y0, x1, y1) display px covered by the points and by the labels drawn above ``labels``."""
    xy = project(renderer, points)
    if len(labels):
        a = project(renderer, labels)
        lw, lh = _LABEL_PX
        xy = np.vstack([xy, a - [lw, 0.0], a + [lw, lh]])
    return np.r_[xy.min(0), xy.max(0)]


def fit_camera(renderer, points, labels, centre, azimuth: float = -90.0, elevation: float = 32.0,
               view_angle: float = 15.0, steps: int = 8) -> None:
    """Point the camera at the rig from above one long side so ``points`` and ``labels`` fill the panel.

    Parameters
    ----------
    renderer : vtkRenderer (its render window has its final size)
    points : (N, 3) float, world mm, that must be inside the panel
    labels : (L, 3) float, world mm, anchors of labels drawn above them (camera names)
    centre : (2,) or (3,) float, world mm, the arena centre (first focal point)
    azimuth, elevation : float
        Viewing direction, degrees (azimuth from +x, counter-clockwise; elevation above the floor).
    view_angle : float
        Vertical view angle, degrees.
    """
    w, h = renderer.GetRenderWindow().GetSize()
    cam = renderer.GetActiveCamera()
    az, el = np.radians(azimuth), np.radians(elevation)
    back = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    allp = np.vstack([np.asarray(points, float).reshape(-1, 3), np.asarray(labels, float).reshape(-1, 3)])
    focal = np.r_[np.asarray(centre, float)[:2], 0.0]
    dist = 2.5 * float(np.ptp(allp, axis=0).max() if len(allp) else 4000.0)
    cam.SetViewAngle(view_angle)
    cam.SetViewUp(0, 0, 1)
    for _ in range(steps):
        cam.SetFocalPoint(*focal)
        cam.SetPosition(*(focal + back * dist))
        cam.SetViewUp(0, 0, 1)
        renderer.ResetCameraClippingRange()
        x0, y0, x1, y1 = _extent(renderer, points, labels)
        need = max((x1 - x0) / (w * (1 - 2 * _MARGIN)), (y1 - y0) / (h * (1 - 2 * _MARGIN)))
        per_px = 2 * dist * np.tan(np.radians(view_angle / 2)) / h  # world mm per display px at the focal plane
        right = np.cross(-back, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, -back)
        focal = focal + per_px * (((x0 + x1) / 2 - w / 2) * right + ((y0 + y1) / 2 - h / 2) * up)
        dist *= need
    cam.SetFocalPoint(*focal)
    cam.SetPosition(*(focal + back * dist))
    renderer.ResetCameraClippingRange()


def focus_camera(renderer, points, share: float = 0.35) -> None:
    """Move the camera (direction kept) so ``points`` (one bird, world mm) are centred and span
    ``share`` of the panel."""
    cam = renderer.GetActiveCamera()
    pts = np.asarray(points, float).reshape(-1, 3)
    centre = pts.mean(0)
    size = max(float(np.ptp(pts, axis=0).max()), 60.0)  # mm; a lone point still gets a close-up
    direction = np.asarray(cam.GetPosition()) - np.asarray(cam.GetFocalPoint())
    direction /= np.linalg.norm(direction)
    dist = size / share / (2 * np.tan(np.radians(cam.GetViewAngle() / 2)))
    cam.SetFocalPoint(*centre)
    cam.SetPosition(*(centre + direction * dist))
    renderer.ResetCameraClippingRange()


def overview_camera(renderer, lo, hi) -> None:
    """Look at the arena [lo, hi] (world mm, x and y) from above one long side, the floor filling the panel.

    The view before the panel has a size (:func:`fit_camera` needs the final one).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre = np.array([*(lo + hi) / 2, 0.0])
    span = float(np.max(hi - lo))
    cam = renderer.GetActiveCamera()
    cam.SetFocalPoint(*centre)
    cam.SetPosition(*(centre + np.array([0.2 * span, -0.9 * span, 0.75 * span])))
    cam.SetViewUp(0, 0, 1)
    renderer.ResetCamera(lo[0], hi[0], lo[1], hi[1], 0.0, 0.1 * span)
    cam.Zoom(1.35)
    renderer.ResetCameraClippingRange()
