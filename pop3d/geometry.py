"""Rotations, vectorised: Rodrigues vectors, matrices, quaternions, SLERP.

Conventions: rotation matrices act on column vectors (``x' = R @ x``); quaternions
are scalar-first ``(w, x, y, z)``, unit norm. Angles are radians. Every function
takes arrays with arbitrary leading dimensions ``(...)``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "rodrigues_to_matrix", "matrix_to_quat", "quat_to_matrix",
    "slerp", "rotation_angle", "skew",
]


def skew(v) -> np.ndarray:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors: ``skew(a) @ b == a x b``."""
    v = np.asarray(v, np.float64)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def rodrigues_to_matrix(rvec) -> np.ndarray:
    """Rotation vectors to matrices (Rodrigues' formula, as ``cv2.Rodrigues``).

    Parameters
    ----------
    rvec : (..., 3) float
        Axis times angle, radians.

    Returns
    -------
    (..., 3, 3) float64
    """
    r = np.asarray(rvec, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1)[..., None, None]
    k = skew(r)
    small = theta < 1e-12
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + a * k + b * (k @ k)


def matrix_to_quat(R) -> np.ndarray:
    """Rotation matrices to unit quaternions (w, x, y, z) with w >= 0.

    Parameters
    ----------
    R : (..., 3, 3) float

    Returns
    -------
    (..., 4) float64
    """
    R = np.asarray(R, dtype=np.float64)
    m = R
    t = np.stack([1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
                  1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                  1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                  1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1)
    best = np.argmax(t, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # Shepperd's method: pick the largest diagonal term for stability.
    cands = [
        np.stack([t[..., 0], m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                  m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], t[..., 1], m[..., 0, 1] + m[..., 1, 0],
                  m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], t[..., 2],
                  m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                  m[..., 1, 2] + m[..., 2, 1], t[..., 3]], -1),
    ]
    for i, c in enumerate(cands):
        sel = best == i
        q[sel] = c[sel]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_matrix(q) -> np.ndarray:
    """Unit quaternions (w, x, y, z) to rotation matrices, (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def slerp(q0, q1, w) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions.

    Parameters
    ----------
    q0, q1 : (..., 4) float
        Quaternions (w, x, y, z); the shorter arc is used.
    w : (...) float
        Interpolation weight in [0, 1] (0 gives q0).

    Returns
    -------
    (..., 4) float64 unit quaternions.
    """
    q0 = np.asarray(q0, np.float64)
    q1 = np.asarray(q1, np.float64)
    w = np.asarray(w, np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    lin = sin < 1e-9
    s = np.where(lin, 1.0, sin)
    a = np.where(lin, 1 - w, np.sin((1 - w) * theta) / s)
    b = np.where(lin, w, np.sin(w * theta) / s)
    q = a * q0 + b * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotation_angle(R_a, R_b=None) -> np.ndarray:
    """Angle (radians) of ``R_a`` or of the relative rotation ``R_a^T R_b``, (..., 3, 3) -> (...)."""
    R = np.asarray(R_a, np.float64)
    if R_b is not None:
        R = np.swapaxes(R, -1, -2) @ np.asarray(R_b, np.float64)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(c, -1.0, 1.0))

