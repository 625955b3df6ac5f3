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

__all__ = ["RigidFit", "kabsch", "apply_rigid", "rotation_of"]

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
    R = rotation_of(H)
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


def rotation_of(H) -> np.ndarray:
    """(T, 3, 3) rotations maximising ``trace(R @ H)``: ``R = V D U^T`` for ``H = U S V^T``.

    ``D = diag(1, 1, sign det(V U^T))`` is the reflection guard of Umeyama eq. (39).
    Where ``det H`` is clearly positive the rotation is the transposed orthogonal
    polar factor of ``H``, found by Higham's scaled Newton iteration
    (``X <- (g X + X^-T / g) / 2``) on whole arrays: a few elementwise passes instead
    of one LAPACK SVD per frame. Rows where it does not converge to 1e-15, and rank
    deficient or reflected ``H`` (3 markers, collinear or noisy layouts), take the SVD.

    Parameters
    ----------
    H : (T, 3, 3) float64, cross-covariance of centred template and measured markers

    Returns
    -------
    (T, 3, 3) float64
    """
    H = np.asarray(H, dtype=np.float64)
    R = np.empty_like(H)
    scale = np.sqrt(_sq(H))
    with np.errstate(all="ignore"):
        X = H / scale[:, None, None]
        det0 = _det(X)
        polar = np.isfinite(det0) & (det0 > 1e-6)
        Q, ok = _polar_newton(X[polar])
    idx = np.flatnonzero(polar)
    R[idx[ok]] = Q[ok].transpose(0, 2, 1)
    rest = np.setdiff1d(np.arange(len(H)), idx[ok], assume_unique=True)
    if rest.size:
        R[rest] = _rotation_svd(H[rest])
    return R


def _sq(X):
    """(N,) squared Frobenius norms of (N, 3, 3) ``X``."""
    X9 = X.reshape(len(X), 9)
    return np.einsum("ni,ni->n", X9, X9)


def _det(X):
    return (X[:, 0, 0] * (X[:, 1, 1] * X[:, 2, 2] - X[:, 1, 2] * X[:, 2, 1])
            - X[:, 0, 1] * (X[:, 1, 0] * X[:, 2, 2] - X[:, 1, 2] * X[:, 2, 0])
            + X[:, 0, 2] * (X[:, 1, 0] * X[:, 2, 1] - X[:, 1, 1] * X[:, 2, 0]))


def _inv_transpose(X):
    """(N, 3, 3) ``X^-T`` from the cofactors (``X^-T = cof(X) / det X``)."""
    C = np.empty_like(X)
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            C[:, i, j] = X[:, i1, j1] * X[:, i2, j2] - X[:, i1, j2] * X[:, i2, j1]
    det = (X[:, 0] * C[:, 0]).sum(-1)
    return C / det[:, None, None]


def _polar_newton(X, iterations: int = 30):
    """Orthogonal polar factors of (N, 3, 3) ``X`` with ``det X > 0``, and (N,) bool converged."""
    step = np.zeros(len(X))
    for k in range(iterations):
        Y = _inv_transpose(X)
        if k < 6:  # Higham's Frobenius-norm scaling; unscaled near convergence
            g = np.sqrt(np.sqrt(_sq(Y) / _sq(X)))[:, None, None]
            nxt = 0.5 * (g * X + Y / g)
        else:
            nxt = 0.5 * (X + Y)
        step = np.abs(nxt - X).reshape(len(X), 9).max(1)
        X = nxt
        if not (step >= 1e-15).any():
            break
    return X, (step < 1e-15) & np.isfinite(X).all((1, 2))


def _rotation_svd(H):
    """:func:`rotation_of` by one SVD per row (the reference computation)."""
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.transpose(0, 2, 1) @ U.transpose(0, 2, 1)))
    d[d == 0] = 1.0
    D = np.ones((len(d), 3))
    D[:, 2] = d  # eq. (39): reflection guard
    return (Vt.transpose(0, 2, 1) * D[:, None, :]) @ U.transpose(0, 2, 1)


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


def apply_rigid(R, t, points):
    """Transform body-frame points to world: ``R @ p + t``.

    Parameters
    ----------
    R : (..., 3, 3) float64
    t : (..., 3) float64, mm
    points : (..., N, 3) float64, body mm (broadcast against R's leading axes)

    Returns
    -------
    (..., N, 3) float64, world mm; NaN where the pose is NaN.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    return np.einsum("...ij,...nj->...ni", R, points) + t[..., None, :]
