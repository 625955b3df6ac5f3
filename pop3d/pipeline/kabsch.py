"""Rigid fits of a marker template to measured markers, vectorised over frames.

The fit is the least-squares rigid transform (no scale) of Arun, Huang & Blostein
(PAMI 1987) / Umeyama (PAMI 1991, eqs. 38-41 with c = 1): it maps template (body
frame) coordinates to world coordinates, ``b = R a + t``. Unlike the reference
pipeline, frames with only 3 of the markers seen are fitted from those 3; fewer
than 3 markers (or 3 nearly collinear ones) give NaN.

The rotation is found in closed form, Horn's quaternion method (JOSA A 1987) with
Theobald's characteristic polynomial (QCP, Acta Cryst. A 2005): Newton's method on
the quartic for the largest eigenvalue, the quaternion from the adjugate. It is the
same optimal rotation as the SVD of Arun / Umeyama (to ~1e-13) at a tenth of the
cost of ``np.linalg.svd`` on (T, 3, 3); frames where it is ill-conditioned (nearly
equal top eigenvalues, Newton not converged) are solved by the SVD.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RigidFit", "kabsch", "rotation_of", "marker_distance_deviation"]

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
    H = np.matmul(ac.transpose(0, 2, 1), bc)  # Umeyama eq. (38), transposed
    R = rotation_of(H, 0.5 * (np.einsum("tmi,tmi->t", ac, ac) + np.einsum("tmi,tmi->t", bc, bc)))
    t = cb - np.einsum("tij,tj->ti", R, ca)
    fitted = np.matmul(template, R.transpose(0, 2, 1)) + t[:, None]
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



def rotation_of(H, bound):
    """(T, 3, 3) proper rotations R maximising tr(R H^T), i.e. ``b ≈ R a`` for ``H = Σ a bᵀ``.

    Parameters
    ----------
    H : (T, 3, 3) float64
        Cross-covariance of the centred template (rows) and measured (columns) markers, mm².
    bound : (T,) float64
        ``(Σ|a|² + Σ|b|²) / 2``, an upper bound of the largest eigenvalue (Newton's start), mm².

    Every quantity is held component-major ((4, 4, T), (T,) rows contiguous): the
    formulas are a few hundred passes over (T,) arrays.
    """
    h = np.ascontiguousarray(np.moveaxis(H, 0, -1))  # (3, 3, T)
    n = _horn_matrix(h)
    c2 = -2.0 * (h * h).sum((0, 1))
    c1 = -8.0 * _det3(h)
    c0 = _det4(n)
    lam = np.array(bound, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        done = _newton_top_root(lam, c2, c1, c0)
        for i in range(4):
            n[i, i] -= lam
        adj = _adjugate(n)  # rank 1 at an eigenvalue: every row is c q
        diag = np.abs(np.stack([adj[i, i] for i in range(4)]))  # (4, T)
        k = diag.argmax(0)
        cols = np.arange(len(lam))
        q = adj[k, :, cols]  # (T, 4)
        qn = np.sqrt((q * q).sum(1))
        ok = done & (diag[k, cols] > 1e-6 * bound**3) & np.isfinite(qn)
    R = _quat_matrix(q / np.where(ok, qn, 1.0)[:, None])
    if not ok.all():
        R[~ok] = _rotation_svd(H[~ok])
    return R


def _newton_top_root(lam, c2, c1, c0, iterations: int = 60):
    """Largest root of λ⁴ + c2 λ² + c1 λ + c0 by Newton from the upper bound ``lam`` (updated in place).

    Monotone from above (all roots are real); frames stop once a step is below
    1e-10 of λ and one more step is taken (quadratic convergence: then ~1e-16).
    Returns (T,) bool: converged.
    """
    active = np.arange(len(lam))
    done = np.zeros(len(lam), bool)
    for _ in range(iterations):
        x, a2, a1, a0 = lam[active], c2[active], c1[active], c0[active]
        x2 = x * x
        step = ((x2 + a2) * x2 + a1 * x + a0) / ((4.0 * x2 + 2.0 * a2) * x + a1)
        step[~np.isfinite(step)] = 0.0
        lam[active] = x - step
        small = np.abs(step) <= 1e-10 * np.abs(x)
        finished = active[small & done[active]]  # two small steps in a row
        done[active] = small
        active = np.setdiff1d(active, finished, assume_unique=True)
        if not active.size:
            break
    done[active] = False
    return done


def _horn_matrix(h):
    """(4, 4, T) symmetric matrix whose top eigenvector is the rotation's quaternion (Horn 1987, eq. 39)."""
    (sxx, sxy, sxz), (syx, syy, syz), (szx, szy, szz) = h
    n = np.empty((4, 4, h.shape[-1]))
    for (i, j), v in {(0, 0): sxx + syy + szz, (0, 1): syz - szy, (0, 2): szx - sxz, (0, 3): sxy - syx,
                      (1, 1): sxx - syy - szz, (1, 2): sxy + syx, (1, 3): szx + sxz,
                      (2, 2): syy - sxx - szz, (2, 3): syz + szy, (3, 3): szz - sxx - syy}.items():
        n[i, j] = n[j, i] = v
    return n


def _det3(a):
    """(T,) determinants of (3, 3, T) matrices."""
    return (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]) - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
            + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))


def _minors(a):
    """2x2 minors of rows (0, 1) and of rows (2, 3) of (4, 4, T) matrices (Laplace expansion)."""
    s = [a[0, 0] * a[1, 1] - a[1, 0] * a[0, 1], a[0, 0] * a[1, 2] - a[1, 0] * a[0, 2],
         a[0, 0] * a[1, 3] - a[1, 0] * a[0, 3], a[0, 1] * a[1, 2] - a[1, 1] * a[0, 2],
         a[0, 1] * a[1, 3] - a[1, 1] * a[0, 3], a[0, 2] * a[1, 3] - a[1, 2] * a[0, 3]]
    c = [a[2, 0] * a[3, 1] - a[3, 0] * a[2, 1], a[2, 0] * a[3, 2] - a[3, 0] * a[2, 2],
         a[2, 0] * a[3, 3] - a[3, 0] * a[2, 3], a[2, 1] * a[3, 2] - a[3, 1] * a[2, 2],
         a[2, 1] * a[3, 3] - a[3, 1] * a[2, 3], a[2, 2] * a[3, 3] - a[3, 2] * a[2, 3]]
    return s, c


def _det4(a):
    """(T,) determinants of (4, 4, T) matrices."""
    s, c = _minors(a)
    return s[0] * c[5] - s[1] * c[4] + s[2] * c[3] + s[3] * c[2] - s[4] * c[1] + s[5] * c[0]


def _adjugate(a):
    """(4, 4, T) adjugates of (4, 4, T) matrices."""
    s, c = _minors(a)
    b = np.empty_like(a)
    b[0, 0] = a[1, 1] * c[5] - a[1, 2] * c[4] + a[1, 3] * c[3]
    b[0, 1] = -a[0, 1] * c[5] + a[0, 2] * c[4] - a[0, 3] * c[3]
    b[0, 2] = a[3, 1] * s[5] - a[3, 2] * s[4] + a[3, 3] * s[3]
    b[0, 3] = -a[2, 1] * s[5] + a[2, 2] * s[4] - a[2, 3] * s[3]
    b[1, 0] = -a[1, 0] * c[5] + a[1, 2] * c[2] - a[1, 3] * c[1]
    b[1, 1] = a[0, 0] * c[5] - a[0, 2] * c[2] + a[0, 3] * c[1]
    b[1, 2] = -a[3, 0] * s[5] + a[3, 2] * s[2] - a[3, 3] * s[1]
    b[1, 3] = a[2, 0] * s[5] - a[2, 2] * s[2] + a[2, 3] * s[1]
    b[2, 0] = a[1, 0] * c[4] - a[1, 1] * c[2] + a[1, 3] * c[0]
    b[2, 1] = -a[0, 0] * c[4] + a[0, 1] * c[2] - a[0, 3] * c[0]
    b[2, 2] = a[3, 0] * s[4] - a[3, 1] * s[2] + a[3, 3] * s[0]
    b[2, 3] = -a[2, 0] * s[4] + a[2, 1] * s[2] - a[2, 3] * s[0]
    b[3, 0] = -a[1, 0] * c[3] + a[1, 1] * c[1] - a[1, 2] * c[0]
    b[3, 1] = a[0, 0] * c[3] - a[0, 1] * c[1] + a[0, 2] * c[0]
    b[3, 2] = -a[3, 0] * s[3] + a[3, 1] * s[1] - a[3, 2] * s[0]
    b[3, 3] = a[2, 0] * s[3] - a[2, 1] * s[1] + a[2, 2] * s[0]
    return b


def _quat_matrix(q):
    """(T, 3, 3) rotation matrices of (T, 4) unit quaternions (w, x, y, z)."""
    w, x, y, z = np.ascontiguousarray(q.T)
    R = np.empty((3, 3, len(q)))
    R[0] = w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[1] = 2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)
    R[2] = 2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z
    return np.ascontiguousarray(np.moveaxis(R, -1, 0))


def _rotation_svd(H):
    """(T, 3, 3) the same rotations by the SVD (Umeyama eq. 39 reflection guard): the ill-conditioned frames."""
    U, _, Vt = np.linalg.svd(H)
    V, Ut = Vt.transpose(0, 2, 1), U.transpose(0, 2, 1)
    d = np.sign(np.linalg.det(V @ Ut))
    d[d == 0] = 1.0
    D = np.ones((len(d), 3))
    D[:, 2] = d
    return (V * D[:, None, :]) @ Ut


def marker_distance_deviation(template, measured) -> np.ndarray:
    """Largest change of any inter-marker distance against the template.

    Parameters
    ----------
    template : (M, 3) float64, body mm
    measured : (T, M, 3) float64, world mm, NaN = not seen

    Returns
    -------
    (T,) float64 mm, NaN where fewer than 2 markers are seen
    """
    tm = np.asarray(template, dtype=np.float64)
    measured = np.asarray(measured, dtype=np.float64)
    i, j = np.triu_indices(tm.shape[0], 1)
    d_t = np.linalg.norm(tm[i] - tm[j], axis=-1)                          # (pairs,)
    x, y, z = np.moveaxis(measured, -1, 0)                                # (T, M) each
    dev = np.square(x[:, i] - x[:, j])  # summed x, y, z in that order (as a sum over the last axis)
    dev += np.square(y[:, i] - y[:, j])
    dev += np.square(z[:, i] - z[:, j])                                   # (T, pairs), mm^2
    np.sqrt(dev, out=dev)
    dev -= d_t
    np.abs(dev, out=dev)                                                  # |distance - template|, mm
    ok = np.isfinite(dev)
    return np.where(ok.any(-1), np.where(ok, dev, -np.inf).max(-1), np.nan)
