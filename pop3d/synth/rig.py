"""The camera rig of a synthetic session and its arena.

Four cameras stand outside the corners of a 3.6 m x 4.2 m arena, 1.53-1.61 m
high, looking in about 33 degrees down, with intrinsics and distortion drawn
around the published 3D-POP calibrations (the CalibrationInfo pickles of sequence 59):
fx ~ 2615 px at 3840x2160, cx, cy near the centre, 5 distortion terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera

__all__ = ["Arena", "ARENA", "make_rig", "look_at"]

FULL_SIZE = (3840, 2160)

# Published seq 59 calibrations: fx, fy, cx, cy and k1, k2, p1, p2, k3.
_REF_K = np.array([[2619.567, 2610.734, 1876.943, 1064.693],
                   [2624.912, 2619.302, 1916.155, 1075.291],
                   [2613.483, 2607.555, 1884.718, 1081.202],
                   [2612.837, 2601.850, 1903.018, 1075.172]])
_REF_D = np.array([[0.0333, -0.0933, -0.0017, -0.0054, 0.1101],
                   [0.0314, -0.0267, 0.0016, 0.0037, 0.0047],
                   [0.0265, -0.0597, -0.0006, -0.0029, 0.0484],
                   [0.0459, -0.1029, -0.0002, 0.0028, 0.0827]])
# Camera centres (x, y) from the same sequence, mm.
_REF_C = np.array([[1972.0, -2469.0], [-1963.0, -2288.0], [-1667.0, 3981.0], [2095.0, 3815.0]])


@dataclass(frozen=True)
class Arena:
    """The floor area the birds walk on (world mm, floor at z = 0).

    Attributes
    ----------
    x_range, y_range : (float, float)
        Floor extent, mm.
    wall_height : float
        Height of the arena walls, mm.
    """

    x_range: tuple[float, float] = (-1800.0, 1800.0)
    y_range: tuple[float, float] = (-1350.0, 2850.0)
    wall_height: float = 600.0

    @property
    def center(self) -> np.ndarray:
        """(2,) floor centre, mm."""
        return np.array([np.mean(self.x_range), np.mean(self.y_range)])


ARENA = Arena()


def look_at(center, target) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV extrinsics of a camera at ``center`` looking at ``target``, z up.

    Parameters
    ----------
    center, target : (3,) float, world mm.

    Returns
    -------
    rvec, tvec : (3,) float64 world -> camera (radians, mm).
    """
    c = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    rvec, _ = cv2.Rodrigues(R)
    return rvec.ravel(), -R @ c


def make_rig(rng: np.random.Generator, resolution=FULL_SIZE, arena: Arena = ARENA) -> list[Camera]:
    """Draw four calibrated cameras.

    Parameters
    ----------
    rng : numpy Generator
    resolution : (W, H)
        Image size; K is that of a 3840x2160 camera scaled pixel-centre aware
        (:meth:`pop3d.camera.Camera.scaled`).
    arena : Arena

    Returns
    -------
    list of Camera
        ``Cam1`` .. ``Cam4``.
    """
    w, h = int(resolution[0]), int(resolution[1])
    cams = []
    for i in range(4):
        fx, fy, cx, cy = _REF_K[i] + rng.normal(0, [8.0, 8.0, 10.0, 6.0])
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        dist = _REF_D[i] * rng.uniform(0.9, 1.1, 5)
        xy = _REF_C[i] + rng.normal(0, 30.0, 2)
        center = np.array([xy[0], xy[1], rng.uniform(1530.0, 1610.0)])
        # Horizontal aim at the arena centre (+- 4 deg), 31-35 deg down.
        d = arena.center - xy
        yaw = np.arctan2(d[1], d[0]) + np.deg2rad(rng.uniform(-4, 4))
        pitch = np.deg2rad(rng.uniform(31.0, 35.0))
        direction = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch),
                              -np.sin(pitch)])
        rvec, tvec = look_at(center, center + direction)
        cam = Camera(K, dist, rvec, tvec, FULL_SIZE, f"Cam{i + 1}")
        if (w, h) != FULL_SIZE:
            cam = cam.scaled(w / FULL_SIZE[0], h / FULL_SIZE[1])
            cam.size = (w, h)
        cams.append(cam)
    return cams
