"""Distances and finiteness over a short last axis (2 px or 3 mm coordinates), one coordinate at a time.

numpy's reductions over a last axis of length 2 or 3 (``np.linalg.norm(..., axis=-1)``,
``np.isfinite(...).all(-1)``) cost several times the arithmetic they do. These add the
same products in the same order (``x0*x0 + x1*x1 [+ x2*x2]``, then ``sqrt``), so every
result is bit for bit numpy's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["distance", "all_finite"]


def distance(a, b) -> np.ndarray:
    """``np.linalg.norm(a - b, axis=-1)``, bit for bit.

    Parameters
    ----------
    a, b : (..., D) float64, broadcastable; D small (2 px, 3 mm)

    Returns
    -------
    (...) float64, NaN where a coordinate is NaN
    """
    d = a[..., 0] - b[..., 0]
    s = d * d
    for i in range(1, a.shape[-1]):
        d = a[..., i] - b[..., i]
        s += d * d
    return np.sqrt(s)


def all_finite(a) -> np.ndarray:
    """``np.isfinite(a).all(-1)``: (...) bool for (..., D) float64."""
    out = np.isfinite(a[..., 0])
    for i in range(1, a.shape[-1]):
        out &= np.isfinite(a[..., i])
    return out
