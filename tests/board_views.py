"""Rendered ChArUco board views with a known camera, for the calibration tests and benchmarks.

The renderer is independent of pop3d's projection code: boards are rendered by inverting the
distortion per output pixel with ``cv2.undistortPoints`` (converged), intersecting each ray with
the board plane and sampling the flat board image with ``cv2.remap``.
"""

from __future__ import annotations

import cv2
import numpy as np

from pop3d.calib import charuco

PX_PER_MM = 5.0
TRUE_K = np.array([[1000.0, 0.0, 652.3], [0.0, 1003.0, 371.8], [0.0, 0.0, 1.0]])
TRUE_DIST = np.array([-0.21, 0.09, 0.0012, -0.0008, -0.015])
SIZE = (1280, 720)


def board_image(board, sx, sy, square_mm):
    w, h = int(sx * square_mm * PX_PER_MM), int(sy * square_mm * PX_PER_MM)
    flat = board.generateImage((w, h), marginSize=0, borderBits=1)
    return cv2.GaussianBlur(flat, (0, 0), 1.5)  # anti-alias: the board is seen ~3x smaller


def render_view(flat, rvec, tvec, K=TRUE_K, dist=TRUE_DIST, size=SIZE, rng=None):
    """Render the flat board seen from pose (rvec, tvec) (board mm -> camera)."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    px = np.stack([u, v], -1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    xy = cv2.undistortPoints(px, K, dist, criteria=crit).reshape(-1, 2)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], 1)
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    n = R[:, 2]
    lam = (n @ t) / (rays @ n)
    pb = (lam[:, None] * rays - t) @ R  # R^T (X - t)
    mx = (pb[:, 0] * PX_PER_MM - 0.5).reshape(h, w).astype(np.float32)
    my = (pb[:, 1] * PX_PER_MM - 0.5).reshape(h, w).astype(np.float32)
    bad = (lam <= 0).reshape(h, w)
    mx[bad] = -1e6
    img = cv2.remap(flat, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=235)
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    if rng is not None:
        img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
    return img


def board_poses(n, sx, sy, square_mm, seed=0):
    """Board poses spread over the image: (n, 3) rvecs and (n, 3) tvecs, mm."""
    rng = np.random.default_rng(seed)
    bw, bh = sx * square_mm, sy * square_mm
    rvecs, tvecs = [], []
    for _ in range(n):
        ang = np.deg2rad(rng.uniform(-35, 35, 3) * np.array([1, 1, 0.5]))
        R, _ = cv2.Rodrigues(ang)
        z = rng.uniform(450, 750)
        # board centre aimed at a random image position, incl. corners
        tx = rng.uniform(-0.45, 0.45) * SIZE[0] * z / TRUE_K[0, 0]
        ty = rng.uniform(-0.4, 0.4) * SIZE[1] * z / TRUE_K[1, 1]
        centre = np.array([bw / 2, bh / 2, 0.0])
        t = np.array([tx, ty, z]) - R @ centre
        rvecs.append(cv2.Rodrigues(R)[0].ravel())
        tvecs.append(t)
    return np.array(rvecs), np.array(tvecs)


SPEC = charuco.BoardSpec(8, 11, 24.0, 18.75, "DICT_4X4_1000")
