"""Pose-noise model of the rigid bodies for the keypoint template solve (:mod:`pop3d.pipeline.template`).

The marker noise ``sigma_m`` (pooled Kabsch residuals) is propagated to a body point q
(relative to the marker centroid) as ``cov(X) = sigma_m^2 (I / n + [q]x L^-1 [q]x^T)``,
L = sum_i (|a_i|^2 I - a_i a_i^T) over the centred template markers.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["BodyNoise", "body_noise"]


@dataclass(frozen=True)
class BodyNoise:
    """Pose-noise model of each rigid body.

    Attributes
    ----------
    sigma_mm : (B, NB) float64, per-axis marker noise from the rigid-fit residuals, mm
    centroid : (B, NB, 3) float64, marker centroid in the body frame, mm
    inertia_inv : (B, NB, 3, 3) float64, inverse of sum (|a|^2 I - a a^T) over centred markers, mm^-2
    n_markers : (B, NB) int64
    """

    sigma_mm: np.ndarray
    centroid: np.ndarray
    inertia_inv: np.ndarray
    n_markers: np.ndarray


def body_noise(marker_pts, residual, n_used) -> BodyNoise:
    """Pose-noise model from templates and Kabsch residuals.

    Parameters
    ----------
    marker_pts : (B, NB, M, 3) float64, template markers, body mm; NaN rows pad
        bodies with fewer than M markers
    residual : (T, B, NB) float64, RMS fit residuals, mm (NaN = no fit)
    n_used : (T, B, NB) int, markers used per fit

    Fits with fewer than min(4, the body's markers) markers or a residual above
    5x the body's median (faults, not noise) are left out of the pooled estimate.
    """
    a = np.asarray(marker_pts, np.float64)
    have: np.ndarray = np.asarray(np.isfinite(a).all(-1))  # (B, NB, M)
    nm = have.sum(2)
    a = np.where(have[..., None], a, 0.0)
    c = a.sum(axis=2) / np.maximum(nm, 1)[..., None]
    q = np.where(have[..., None], a - c[:, :, None], 0.0)
    L = (np.einsum("bjmi,bjmi->bjm", q, q)[..., None, None] * np.eye(3)
         - np.einsum("bjmi,bjmk->bjmik", q, q)).sum(2)
    ok = np.isfinite(residual) & (n_used >= np.clip(nm, 3, 4)[None])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(np.where(ok, residual, np.nan), axis=0)
    ok &= residual <= 5.0 * med  # swaps / displaced markers are not noise (see poses.suspect_fits)
    n = np.where(ok, n_used, 0)
    ss = np.where(ok, residual**2 * n, 0.0).sum(0)
    dof = np.where(ok, 3 * n - 6, 0).sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma = np.sqrt(ss / dof)
    return BodyNoise(np.where(dof > 0, sigma, 0.0), c, np.linalg.pinv(L), np.maximum(nm, 1))
