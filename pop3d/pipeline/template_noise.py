"""Noise models of the keypoint template solve (:mod:`pop3d.pipeline.template`): rigid-body pose noise and
click noise.

The click noise is pooled from per-frame multi-view triangulation residuals (:func:`click_triangulation`;
pose errors do not enter them). The marker noise ``sigma_m`` (pooled Kabsch residuals) is propagated to a body point q
(relative to the marker centroid) as ``cov(X) = sigma_m^2 (I / n + [q]x L^-1 [q]x^T)``,
L = sum_i (|a_i|^2 I - a_i a_i^T) over the centred template markers.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .triangulate import triangulate_points

__all__ = ["BodyNoise", "body_noise", "click_triangulation", "click_noise_px"]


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


def click_triangulation(clicks, cameras, outlier_px: float = 10.0):
    """Per-frame multi-view triangulation of the clicks and the pooled click noise from its residuals.

    It depends on the clicks and cameras only, so the time-offset search computes it once
    and passes it to every :func:`solve_templates` (``triangulation=``).

    Parameters
    ----------
    clicks : (C, Fa, B, K, 2) float64, px; NaN = no click
    cameras : list of C Camera
    outlier_px : float, triangulation outlier threshold, px

    Returns
    -------
    (sigma_px, points (Fa, B, K, 3) world mm NaN where not triangulated, dof) : (float, ndarray, float)
    """
    clicks = np.asarray(clicks, np.float64)
    C = clicks.shape[0]
    px = clicks.reshape(C, -1, 2)
    tr = triangulate_points(px, cameras, outlier_px=outlier_px)
    res = np.where(tr.used, tr.residuals, np.nan)
    n = tr.used.sum(0)
    rss = np.nansum(res**2, axis=0)
    keep = (n >= 2) & np.isfinite(tr.points).all(1)
    dof = (2 * n - 3)[keep].sum()
    sigma = float(np.sqrt(rss[keep].sum() / dof)) if dof > 0 else np.nan
    return sigma, tr.points.reshape(clicks.shape[1:-1] + (3,)), float(dof)


def click_noise_px(sigma) -> float:
    """The click noise a solve uses (px): ``sigma`` (given, or :func:`click_triangulation`'s estimate), 1 px
    when that is not a positive number (too few multi-view clicks to estimate it)."""
    sigma = float(sigma)
    return sigma if np.isfinite(sigma) and sigma > 0 else 1.0
