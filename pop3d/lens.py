"""OpenCV's pinhole + distortion model in plain numpy, with Jacobians.

The model (OpenCV ``calib3d`` docs, rational + tangential terms, no thin prism):

    X_c = R X + t,  x = X_c / Z_c,  y = Y_c / Z_c,  r2 = x^2 + y^2
    rad = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    x'  = x rad + 2 p1 x y + p2 (r2 + 2 x^2)
    y'  = y rad + p1 (r2 + 2 y^2) + 2 p2 x y
    u   = fx x' + s y' + cx,   v = fy y' + cy

Unlike ``cv2.projectPoints`` it keeps the skew ``s = K[0, 1]``, never builds a
Jacobian unless asked, and works on any leading shape. Pixel centres are at
integer coordinates (OpenCV).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Lens",
    "distort",
    "distort_jacobian",
    "lens_of",
    "project",
    "project_jacobian",
    "project_jacobian_parts",
    "project_xy",
    "undistort",
]


@dataclass(frozen=True)
class Lens:
    """The numbers of one camera, unpacked for fast numpy evaluation.

    Attributes
    ----------
    R : (3, 3) float64, world -> camera rotation
    t : (3,) float64, world -> camera translation, mm
    fx, fy, cx, cy, skew : float, px
    k : (6,) float64, radial k1..k6 (rational model; zeros when absent)
    p : (2,) float64, tangential p1, p2
    size : (W, H) px
    """

    R: np.ndarray
    t: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float
    k: np.ndarray
    p: np.ndarray
    size: tuple

    @property
    def center(self) -> np.ndarray:
        """(3,) float64: camera centre, world mm."""
        return -self.R.T @ self.t


def lens_of(camera) -> Lens:
    """Unpack a :class:`pop3d.camera.Camera` (K, dist, R, tvec, size) into a :class:`Lens`."""
    K = np.asarray(camera.K, dtype=np.float64)
    d = np.zeros(14)
    dist = np.asarray(camera.dist, dtype=np.float64).ravel()
    d[: len(dist)] = dist
    if np.any(d[8:] != 0):
        raise ValueError(f"camera {getattr(camera, 'name', '')!r}: thin-prism/tilt distortion terms are not supported")
    R = np.asarray(camera.R, dtype=np.float64)
    t = np.asarray(camera.tvec, dtype=np.float64).reshape(3)
    k = np.array([d[0], d[1], d[4], d[5], d[6], d[7]])
    return Lens(R=R, t=t, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], skew=K[0, 1],
                k=k, p=d[2:4].copy(), size=tuple(int(v) for v in camera.size))


def _radial(lens: Lens, r2):
    k1, k2, k3, k4, k5, k6 = lens.k
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if k4 == 0 and k5 == 0 and k6 == 0:
        return num, None, None
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    return num / den, num, den


def distort(lens: Lens, x, y):
    """Apply lens distortion to normalised coordinates.

    Parameters
    ----------
    x, y : (...) float64, normalised image coordinates (X_c / Z_c, Y_c / Z_c)

    Returns
    -------
    xd, yd : (...) float64, distorted normalised coordinates
    """
    p1, p2 = lens.p
    r2 = x * x + y * y
    rad = _radial(lens, r2)[0]
    xy2 = 2.0 * x * y
    xd = x * rad + p1 * xy2 + p2 * (r2 + 2.0 * x * x)
    yd = y * rad + p1 * (r2 + 2.0 * y * y) + p2 * xy2
    return xd, yd


def distort_jacobian(lens: Lens, x, y):
    """Distorted coordinates and their 2x2 Jacobian w.r.t. (x, y).

    Returns
    -------
    xd, yd : (...) float64
    J : (..., 2, 2) float64, d(xd, yd) / d(x, y)
    """
    xd, yd, (a, b, c, d) = _distort_parts(lens, x, y)
    J = np.empty(np.shape(x) + (2, 2))
    J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1] = a, b, c, d
    return xd, yd, J


def undistort(lens: Lens, px, iterations: int = 20, tol: float = 1e-14):
    """Invert the distortion: pixels -> undistorted normalised coordinates.

    Newton's method on ``distort(x) = x_d`` started from ``x_d``; converges to
    ``tol`` (normalised units, ~1e-11 px at 4K) in a handful of iterations for
    calibrations like 3D-POP's, unlike ``cv2.undistortPoints``' default 5 fixed-point steps.

    Parameters
    ----------
    px : (..., 2) float64, pixels; NaN in -> NaN out

    Returns
    -------
    (..., 2) float64, normalised coordinates (X_c / Z_c, Y_c / Z_c)
    """
    px = np.asarray(px, dtype=np.float64)
    yd = (px[..., 1] - lens.cy) / lens.fy
    xd = (px[..., 0] - lens.cx - lens.skew * yd) / lens.fx
    x, y = xd.copy(), yd.copy()
    if not (np.any(lens.k) or np.any(lens.p)):
        return np.stack([x, y], axis=-1)
    for _ in range(iterations):
        fx_, fy_, (a, b, c, d) = _distort_parts(lens, x, y)
        ex, ey = fx_ - xd, fy_ - yd
        det = a * d - b * c
        dx = (d * ex - b * ey) / det
        dy = (a * ey - c * ex) / det
        x -= dx
        y -= dy
        step = np.nanmax(np.abs(dx) + np.abs(dy)) if dx.size else 0.0
        if not np.isfinite(step) or step < tol:
            break
    return np.stack([x, y], axis=-1)


def project(lens: Lens, points):
    """Project world points to pixels with distortion.

    Parameters
    ----------
    points : (..., 3) float64, world mm; NaN in -> NaN out

    Returns
    -------
    px : (..., 2) float64, pixels
    z : (...) float64, depth along the optical axis, mm (<= 0: behind the camera)
    """
    P = np.asarray(points, dtype=np.float64)
    R, t = lens.R, lens.t
    X = P[..., 0] * R[0, 0] + P[..., 1] * R[0, 1] + P[..., 2] * R[0, 2] + t[0]
    Y = P[..., 0] * R[1, 0] + P[..., 1] * R[1, 1] + P[..., 2] * R[1, 2] + t[1]
    Z = P[..., 0] * R[2, 0] + P[..., 1] * R[2, 1] + P[..., 2] * R[2, 2] + t[2]
    x = X / Z
    y = Y / Z
    xd, yd = distort(lens, x, y)
    out = np.empty(P.shape[:-1] + (2,))
    out[..., 0] = lens.fx * xd + lens.skew * yd + lens.cx
    out[..., 1] = lens.fy * yd + lens.cy
    return out, Z


def project_xy(lens: Lens, points):
    """Like :func:`project` but returns u, v, z as separate (...) arrays (fewer copies)."""
    P = np.asarray(points, dtype=np.float64)
    R, t = lens.R, lens.t
    px, py, pz = P[..., 0], P[..., 1], P[..., 2]
    Z = px * R[2, 0] + py * R[2, 1] + pz * R[2, 2] + t[2]
    iz = 1.0 / Z
    x = (px * R[0, 0] + py * R[0, 1] + pz * R[0, 2] + t[0]) * iz
    y = (px * R[1, 0] + py * R[1, 1] + pz * R[1, 2] + t[1]) * iz
    xd, yd = distort(lens, x, y)
    u = lens.fx * xd
    if lens.skew:
        u += lens.skew * yd
    u += lens.cx
    v = lens.fy * yd
    v += lens.cy
    return u, v, Z


def project_jacobian(lens: Lens, points):
    """Project world points and return d(px)/d(world point).

    Parameters
    ----------
    points : (N, 3) float64, world mm

    Returns
    -------
    px : (N, 2) float64, pixels
    J : (N, 2, 3) float64, px per mm
    z : (N,) float64, depth, mm
    """
    P = np.asarray(points, dtype=np.float64)
    Xc = P @ lens.R.T + lens.t
    Z = Xc[..., 2]
    x = Xc[..., 0] / Z
    y = Xc[..., 1] / Z
    xd, yd, Jd = distort_jacobian(lens, x, y)
    px = np.empty(P.shape[:-1] + (2,))
    px[..., 0] = lens.fx * xd + lens.skew * yd + lens.cx
    px[..., 1] = lens.fy * yd + lens.cy
    iz = 1.0 / Z
    A = np.empty(P.shape[:-1] + (2, 3))  # d(xd, yd) / d(X_c): Jd @ Jn, written out
    for i in range(2):
        A[..., i, 0] = Jd[..., i, 0] * iz
        A[..., i, 1] = Jd[..., i, 1] * iz
        A[..., i, 2] = -(Jd[..., i, 0] * x + Jd[..., i, 1] * y) * iz
    if lens.skew:
        A[..., 0, :] = lens.fx * A[..., 0, :] + lens.skew * A[..., 1, :]
    else:
        A[..., 0, :] *= lens.fx
    A[..., 1, :] *= lens.fy
    J = A @ lens.R
    return px, J, Z


def project_jacobian_parts(lens: Lens, x0, x1, x2):
    """:func:`project_jacobian` on coordinate arrays, every term a separate (N,) array.

    The same numbers as :func:`project_jacobian` without (N, 2, 3) blocks or batched
    small matrix products: element-wise arithmetic only (several times faster on
    large N; what the vectorised Gauss-Newton of :mod:`pop3d.pipeline.triangulate` uses).

    Parameters
    ----------
    x0, x1, x2 : (N,) float64, world mm (X, Y, Z)

    Returns
    -------
    u, v : (N,) float64, pixels
    z : (N,) float64, depth along the optical axis, mm
    ju, jv : tuple of 3 (N,) float64, d(u)/d(X, Y, Z) and d(v)/d(X, Y, Z), px per mm
    """
    R, t = lens.R, lens.t
    Z = x0 * R[2, 0] + x1 * R[2, 1] + x2 * R[2, 2] + t[2]
    iz = 1.0 / Z
    x = (x0 * R[0, 0] + x1 * R[0, 1] + x2 * R[0, 2] + t[0]) * iz
    y = (x0 * R[1, 0] + x1 * R[1, 1] + x2 * R[1, 2] + t[1]) * iz
    xd, yd, (a, b, c, d) = _distort_parts(lens, x, y)
    u = lens.fx * xd + lens.skew * yd + lens.cx
    v = lens.fy * yd + lens.cy
    # d(xd, yd) / d(X_c) = Jd @ [[1/Z, 0, -x/Z], [0, 1/Z, -y/Z]]
    ex = (a * iz, b * iz, -(a * x + b * y) * iz)
    ey = (c * iz, d * iz, -(c * x + d * y) * iz)
    cu = [lens.fx * ex[i] + lens.skew * ey[i] for i in range(3)] if lens.skew else \
        [lens.fx * ex[i] for i in range(3)]
    cv = [lens.fy * ey[i] for i in range(3)]
    ju = tuple(cu[0] * R[0, j] + cu[1] * R[1, j] + cu[2] * R[2, j] for j in range(3))
    jv = tuple(cv[0] * R[0, j] + cv[1] * R[1, j] + cv[2] * R[2, j] for j in range(3))
    return u, v, Z, ju, jv


def _distort_parts(lens: Lens, x, y):
    """Distorted coordinates and the four entries of their Jacobian (see :func:`distort_jacobian`)."""
    k1, k2, k3, k4, k5, k6 = lens.k
    p1, p2 = lens.p
    r2 = x * x + y * y
    rad, num, den = _radial(lens, r2)
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    if den is None:
        drad = dnum
    else:
        dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
        drad = (dnum * den - num * dden) / (den * den)
    xy = x * y
    xd = x * rad + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
    yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
    off = 2.0 * xy * drad + 2.0 * p1 * x + 2.0 * p2 * y
    a = rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x
    d = rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x
    return xd, yd, (a, off, off, d)
