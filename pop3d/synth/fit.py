"""Batched rigid fits, as the reference pipeline computes poses (Arun / Kabsch).

Kept inside the generator on purpose: the synthetic "published" annotation must
come from its own implementation, not from the pipeline code it will test.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rigid_fit", "transform", "rotation_error_deg"]


def rigid_fit(template, measured) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid pose mapping a template onto measured markers (no scale).

    Parameters
    ----------
    template : (M, 3) float, body frame mm.
    measured : (..., M, 3) float, world mm; NaN = marker not seen.

    Returns
    -------
    R : (..., 3, 3) float64
        NaN where any marker of that sample is NaN (the reference then drops the pose).
    t : (..., 3) float64, mm; ``measured ~ R @ template + t``.
    """
    a = np.asarray(template, dtype=np.float64)
    b = np.asarray(measured, dtype=np.float64)
    ok = np.all(np.isfinite(b), axis=(-1, -2))
    b = np.where(ok[..., None, None], b, a)
    ca, cb = a.mean(axis=0), b.mean(axis=-2)
    H = np.einsum("mi,...mj->...ij", a - ca, b - cb[..., None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros(H.shape)
    D[..., 0, 0], D[..., 1, 1], D[..., 2, 2] = 1.0, 1.0, d
    R = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)
    t = cb - np.einsum("...ij,j->...i", R, ca)
    R[~ok], t[~ok] = np.nan, np.nan
    return R, t


def transform(R, t, points) -> np.ndarray:
    """Body points to world: (..., 3, 3), (..., 3), (N, 3) -> (..., N, 3)."""
    return np.einsum("...ij,nj->...ni", R, np.asarray(points, dtype=np.float64)) + t[..., None, :]


def rotation_error_deg(R_a, R_b) -> np.ndarray:
    """(...,) float64: angle of ``R_a^T R_b`` in degrees."""
    c = (np.einsum("...ij,...ij->...", R_a, R_b) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
