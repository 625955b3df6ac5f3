"""A 3D-POP-like rig of 4 cameras for the pipeline tests (built with cv2, not pop3d maths)."""

from __future__ import annotations

import cv2
import numpy as np

from pop3d.camera import Camera
from pop3d.synth.rig import look_at  # noqa: F401  (the one look-at builder; the tail-rule test imports it from here)

# the published 3D-POP intrinsics of sequence 59 (CalibrationInfo pickles)
INTRINSICS = [
    (2619.567, 2610.734, 1876.943, 1064.693, [0.0333, -0.0933, -0.0017, -0.0054, 0.1101]),
    (2624.912, 2619.302, 1916.155, 1075.291, [0.0314, -0.0267, 0.0016, 0.0037, 0.0047]),
    (2613.483, 2607.555, 1884.718, 1081.202, [0.0265, -0.0597, -0.0006, -0.0029, 0.0484]),
    (2612.837, 2601.850, 1903.018, 1075.172, [0.0459, -0.1029, -0.0002, 0.0028, 0.0827]),
]
CENTRES = np.array([[1972.0, -2469, 1574], [-1963, -2288, 1606], [-1667, 3981, 1591], [2095, 3815, 1530]])
TARGET = np.array([0.0, 700.0, 150.0])


def rig(scale: float = 1.0, skew: float = 0.0):
    """4 cameras at the arena corners (4K, distortion), optionally scaled down."""
    cams = []
    for i, (fx, fy, cx, cy, d) in enumerate(INTRINSICS):
        K = np.array([[fx, skew, cx], [0, fy, cy], [0, 0, 1.0]])
        rvec, tvec = look_at(CENTRES[i], TARGET)
        cam = Camera(K, np.array(d), rvec, tvec, (3840, 2160), f"Cam{i + 1}")
        cams.append(cam.scaled(scale) if scale != 1.0 else cam)
    return cams


def cv_project(cam, points):
    """Independent projection through cv2.projectPoints (no skew), (N, 3) -> (N, 2)."""
    p, _ = cv2.projectPoints(np.asarray(points, np.float64).reshape(-1, 1, 3), cam.rvec, cam.tvec, cam.K, cam.dist)
    return p.reshape(-1, 2)


def arena_points(n, rng):
    """(n, 3) random points over the arena floor area, z 50-300 mm."""
    return np.column_stack([rng.uniform(-900, 900, n), rng.uniform(-300, 1700, n), rng.uniform(50, 300, n)])
