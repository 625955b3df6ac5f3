"""A tiny hand-made sequence for reader/writer tests (no synthesis, no video)."""

import numpy as np

from pop3d.bbox import published_bbox
from pop3d.camera import Camera
from pop3d.sequence import Sequence
from pop3d.species import default_species
from pop3d.sync import SyncMap


def ring_cameras(n=4, size=(3840, 2160)):
    """n cameras on a ring 3 m out, 1.6 m up, looking at the arena centre."""
    cams = []
    for i in range(n):
        a = 2 * np.pi * (i + 0.5) / n
        c = np.array([3000 * np.cos(a), 3000 * np.sin(a), 1600.0])
        z = -c / np.linalg.norm(c)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        import cv2

        rvec = cv2.Rodrigues(R)[0].ravel()
        K = np.array([[2600.0 * size[0] / 3840, 0, size[0] / 2 - 0.5],
                      [0, 2600.0 * size[0] / 3840, size[1] / 2 - 0.5], [0, 0, 1]])
        cams.append(Camera(K, [0.03, -0.06, -0.002, -0.002, 0.05], rvec, -R @ c, size, f"Cam{i + 1}"))
    return cams


def small_sequence(n_frames=12, birds=("452_0107", "54_0107"), seed=0):
    rng = np.random.default_rng(seed)
    sp = default_species()
    B, P = len(birds), sp.n_points
    p3 = rng.normal(0, 60, size=(n_frames, B, P, 3)) + np.array([0, 0, 180.0])
    p3[min(3, n_frames - 1), 0, sp.body_point_index("hd")] = np.nan  # head untracked in frame 3
    cams = ring_cameras()
    p2 = np.stack([c.project(p3) for c in cams])
    box = np.stack([published_bbox(p2[i], sp.point_is_marker) for i in range(len(cams))])
    p2 = np.where(np.stack([c.in_image(p2[i]) for i, c in enumerate(cams)])[..., None], p2, np.nan)
    sync = [SyncMap(np.array([0, 150, 300]), np.array([101, 601, 1101])) for _ in cams]
    return Sequence("Sequence7_n02_01072022", None, sp, list(birds), cams, p3, p2, box, None,
                    sync, [n_frames] * len(cams), [], {}, [])
