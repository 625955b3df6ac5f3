"""Pinhole cameras with OpenCV's lens distortion model.

Conventions (see docs/architecture.md):

* extrinsics map world to camera: ``X_cam = R(rvec) @ X_world + tvec``, millimetres;
* pixels follow OpenCV: origin top-left, centres of pixels at integer coordinates;
* ``K`` may carry a skew term ``K[0, 1]`` (MATLAB / Label3D calibrations do);
  ``cv2.projectPoints`` silently ignores it, :meth:`Camera.project` does not;
* ``dist`` is OpenCV's order ``k1, k2, p1, p2[, k3[, k4, k5, k6]]``.

Projection is plain numpy on whole arrays (the one implementation of the lens
model is :mod:`pop3d.lens`): it agrees with ``cv2.projectPoints`` to 1e-6 px (when
there is no skew) without computing a Jacobian per point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from . import lens as _lens
from .geometry import rodrigues_to_matrix

__all__ = ["Camera", "scale_pixels"]


def scale_pixels(px: ArrayLike, sx: float, sy: float | None = None) -> np.ndarray:
    """Map pixel coordinates to an image scaled by ``s`` (pixel-centre aware).

    ``x' = (x + 0.5) * s - 0.5``: plain ``x * s`` is 1.5 px off for a quarter-size
    proxy of a 4K frame.

    Parameters
    ----------
    px : (..., 2) float, px in the original image.
    sx, sy : float
        Scale factors (new size / old size); ``sy`` defaults to ``sx``.
    """
    sy = sx if sy is None else sy
    p = np.asarray(px, dtype=np.float64)
    return (p + 0.5) * np.array([sx, sy]) - 0.5


def _check_dist(dist) -> np.ndarray:
    d = np.asarray(dist, dtype=np.float64).ravel()
    if d.size not in (0, 4, 5, 8):
        raise ValueError(f"distortion must have 0, 4, 5 or 8 coefficients, got {d.size}")
    return d


@dataclass
class Camera:
    """A calibrated camera.

    Parameters
    ----------
    K : (3, 3) float64
        Intrinsic matrix in px; ``K[0, 1]`` is the skew (0 for OpenCV calibrations).
    dist : (n,) float64
        Distortion coefficients, OpenCV order (n = 0, 4, 5 or 8).
    rvec, tvec : (3,) float64
        World -> camera rotation vector (radians) and translation (mm).
    size : (int, int)
        Image width and height in px.
    name : str
        "Cam1" ...
    """

    K: np.ndarray
    dist: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    size: tuple[int, int]
    name: str = ""
    _R: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.dist = _check_dist(self.dist)
        self.rvec = np.asarray(self.rvec, dtype=np.float64).reshape(3)
        self.tvec = np.asarray(self.tvec, dtype=np.float64).reshape(3)
        self.size = (int(self.size[0]), int(self.size[1]))
        self._R = rodrigues_to_matrix(self.rvec)

    # ----- geometry -----------------------------------------------------------
    @property
    def R(self) -> np.ndarray:
        """(3, 3) world -> camera rotation."""
        return self._R

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world mm (``-R^T t``)."""
        return -self._R.T @ self.tvec

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix ``K [R | t]`` (no distortion)."""
        return self.K @ np.hstack([self._R, self.tvec[:, None]])

    @property
    def optical_axis(self) -> np.ndarray:
        """(3,) unit viewing direction in world coordinates."""
        return self._R[2].copy()

    def to_camera(self, points: ArrayLike) -> np.ndarray:
        """World mm -> camera frame mm, (..., 3) -> (..., 3)."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self._R.T + self.tvec

    def in_front(self, points: ArrayLike, min_depth: float = 1.0) -> np.ndarray:
        """(...,) bool: point is at least ``min_depth`` mm in front of the camera."""
        return self.to_camera(points)[..., 2] > min_depth

    @property
    def lens(self) -> "_lens.Lens":
        """The unpacked numbers for :mod:`pop3d.lens` (made afresh: K and dist may change)."""
        return _lens.lens_of(self)

    def project(self, points: ArrayLike) -> np.ndarray:
        """Project world points to pixels, with distortion and skew.

        Parameters
        ----------
        points : (..., 3) float, world mm. NaN propagates.

        Returns
        -------
        (..., 2) float64, px (OpenCV convention). Points behind the camera are
        projected too (as OpenCV does); test them with :meth:`in_front`.
        """
        return _lens.project(self.lens, points)[0]

    def pixels_to_normalized(self, px: ArrayLike) -> np.ndarray:
        """px -> distorted normalised coordinates (inverse of K, with skew)."""
        p = np.asarray(px, dtype=np.float64)
        K = self.K
        y = (p[..., 1] - K[1, 2]) / K[1, 1]
        x = (p[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=-1)

    def undistort_points(self, px: ArrayLike) -> np.ndarray:
        """px -> undistorted normalised coordinates ``X/Z, Y/Z``, (..., 2) -> (..., 2).

        Newton's method to convergence (OpenCV's default of 5 fixed-point
        iterations leaves up to 0.7 mm of triangulation error with strong distortion).
        """
        return _lens.undistort(self.lens, px)

    def rays(self, px: ArrayLike) -> np.ndarray:
        """Unit viewing rays in world coordinates through pixels, (..., 2) -> (..., 3)."""
        xy = self.undistort_points(px)
        d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1) @ self._R
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def in_image(self, px: ArrayLike) -> np.ndarray:
        """(...,) bool: 0 <= x <= W and 0 <= y <= H (the published rule)."""
        p = np.asarray(px)
        w, h = self.size
        with np.errstate(invalid="ignore"):
            return (p[..., 0] >= 0) & (p[..., 1] >= 0) & (p[..., 0] <= w) & (p[..., 1] <= h)

    def scaled(self, sx: float, sy: float | None = None) -> "Camera":
        """The same camera for an image scaled by ``sx`` (``sy``), pixel-centre aware."""
        sy = sx if sy is None else sy
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        size = (int(round(self.size[0] * sx)), int(round(self.size[1] * sy)))
        return Camera(K, self.dist.copy(), self.rvec.copy(), self.tvec.copy(), size, self.name)

    def with_pose(self, rvec: ArrayLike, tvec: ArrayLike) -> "Camera":
        """A copy with other extrinsics."""
        return Camera(self.K.copy(), self.dist.copy(), np.asarray(rvec, dtype=np.float64),
                      np.asarray(tvec, dtype=np.float64), self.size, self.name)
