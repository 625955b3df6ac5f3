"""Rigid fits of a marker template to measured markers, vectorised over frames.

The fit is the least-squares rigid transform (no scale) of Arun, Huang & Blostein
(PAMI 1987) / Umeyama (PAMI 1991, eqs. 38-41 with c = 1): it maps template (body
frame) coordinates to world coordinates, ``b = R a + t``. Unlike the reference
pipeline, frames with only 3 of the markers seen are fitted from those 3; fewer
than 3 markers (or 3 nearly collinear ones) give NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RigidFit", "kabsch"]

#: smallest second singular value (mm) of the used template markers, centred;
#: below it the markers are collinear and the rotation about their line is free.
MIN_SPREAD_MM = 1.0


@dataclass(frozen=True)
class RigidFit:
    """Rigid fits of one body over T frames.

    Attributes
    ----------
    R : (T, 3, 3) float64
        Rotation body -> world; NaN where the fit failed.
    t : (T, 3) float64
        Translation, world mm; NaN where the fit failed.
    residual : (T,) float64
        RMS distance (mm) between fitted and measured markers over the markers used.
    n_used : (T,) int64
        Markers used (finite in both template and measurement).
    """

    R: np.ndarray
    t: np.ndarray
    residual: np.ndarray
    n_used: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """(T,) bool: frames with a valid fit."""
        return np.isfinite(self.t[..., 0])


def kabsch(template, measured, min_markers: int = 3) -> RigidFit:
    """Fit ``measured ≈ R @ template + t`` per frame.

    Parameters
    ----------
    template : (M, 3) or (T, M, 3) float64
        Marker positions in the body frame, mm; NaN = marker not in the template.
    measured : (T, M, 3) float64
        Measured marker positions, world mm; NaN = not seen in that frame.
    min_markers : int
        Fewest markers to fit (at least 3).

    Returns
    -------
    RigidFit
        Per-frame rotation, translation, residual RMS (mm) and markers used.
    """
    measured = np.asarray(measured, dtype=np.float64)
    if measured.ndim != 3 or measured.shape[-1] != 3:
        raise ValueError(f"measured must be (T, M, 3), got {measured.shape}")
    template = np.asarray(template, dtype=np.float64)
    fixed = template.ndim == 2
    template = np.broadcast_to(template, measured.shape)
    min_markers = max(3, int(min_markers))
    w = (np.isfinite(measured).all(-1) & np.isfinite(template).all(-1))  # (T, M)
    n = w.sum(-1)
    wf = w[..., None].astype(np.float64)
    a = np.where(w[..., None], template, 0.0)
    b = np.where(w[..., None], measured, 0.0)
    nn = np.maximum(n, 1)[:, None]
    ca = a.sum(1) / nn  # (T, 3) centroids
    cb = b.sum(1) / nn
    ac = (a - ca[:, None]) * wf
    bc = (b - cb[:, None]) * wf
    H = np.einsum("tmi,tmj->tij", ac, bc)  # Umeyama eq. (38), transposed
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.transpose(0, 2, 1) @ U.transpose(0, 2, 1)))
    d[d == 0] = 1.0
    D = np.ones((len(d), 3))
    D[:, 2] = d  # eq. (39): reflection guard
    R = (Vt.transpose(0, 2, 1) * D[:, None, :]) @ U.transpose(0, 2, 1)
    t = cb - np.einsum("tij,tj->ti", R, ca)
    fitted = np.einsum("tij,tmj->tmi", R, template) + t[:, None]
    err2 = np.where(w, ((fitted - measured) ** 2).sum(-1), 0.0)
    residual = np.sqrt(err2.sum(-1) / nn[:, 0])
    spread = _spread(template, w) if fixed else (np.linalg.svd(ac, compute_uv=False)[:, 1] if len(ac) else np.zeros(0))
    bad = (n < min_markers) | (spread < MIN_SPREAD_MM)
    R[bad] = np.nan
    t[bad] = np.nan
    residual[bad] = np.nan
    return RigidFit(R=R, t=t, residual=residual, n_used=n.astype(np.int64))


def _spread(template, w):
    """(T,) second singular value of the centred used template markers, one SVD per marker subset."""
    code = (w * (1 << np.arange(w.shape[1]))).sum(1)
    out = np.zeros(len(code))
    for c in np.unique(code):
        m = w[np.argmax(code == c)]
        if m.sum() < 2:
            continue
        a = template[0, m] - template[0, m].mean(0)
        out[code == c] = np.linalg.svd(a, compute_uv=False)[1]
    return out

