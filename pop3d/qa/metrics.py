"""Accuracy metrics: RMSE (px or mm) and PCK relative to the bounding-box width, per keypoint.

Errors are Euclidean distances between predictions and reference points
(manual annotations or synthetic ground truth); pairs with a NaN on either side
are left out and counted in ``n``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pop3d.errors import Pop3dError

__all__ = ["KeypointMetrics", "point_errors", "rmse", "pck", "keypoint_metrics"]


def point_errors(pred, truth) -> np.ndarray:
    """Euclidean errors.

    Parameters
    ----------
    pred, truth : (..., K, D) float64, px (D=2) or mm (D=3), NaN = missing

    Returns
    -------
    (..., K) float64, same unit, NaN where either side is missing
    """
    a, b = np.asarray(pred, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if a.shape != b.shape:
        raise Pop3dError(f"metrics: prediction shape {a.shape} differs from reference {b.shape}")
    return np.linalg.norm(a - b, axis=-1)


def rmse(errors) -> tuple[np.ndarray, float]:
    """Root-mean-square error per keypoint and pooled over all keypoints.

    Parameters
    ----------
    errors : (..., K) float64, NaN = not counted

    Returns
    -------
    per_keypoint : (K,) float64 (NaN where a keypoint has no pair)
    overall : float, over every finite error
    """
    e = np.asarray(errors, dtype=np.float64).reshape(-1, np.shape(errors)[-1])
    ok = np.isfinite(e)
    n = ok.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        per = np.sqrt(np.where(ok, e * e, 0.0).sum(0) / n)
    overall = float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else float("nan")
    return np.where(n > 0, per, np.nan), overall


def pck(errors, bbox_width, thresholds=(0.05, 0.10)) -> np.ndarray:
    """Percentage of correct keypoints: error below a fraction of the box width.

    Parameters
    ----------
    errors : (..., K) float64, px, NaN = not counted
    bbox_width : (...) float64, px (broadcast over K)
    thresholds : sequence of float, fractions of the width

    Returns
    -------
    (len(thresholds), K) float64, fraction in [0, 1] (NaN where a keypoint has no pair)
    """
    e = np.asarray(errors, dtype=np.float64)
    w = np.asarray(bbox_width, dtype=np.float64)[..., None]
    rel = e / w
    ok = np.isfinite(rel)
    flat_ok = ok.reshape(-1, e.shape[-1])
    flat = np.where(ok, rel, np.inf).reshape(-1, e.shape[-1])
    n = flat_ok.sum(0)
    out = np.array([(flat < t).sum(0) / np.maximum(n, 1) for t in thresholds], dtype=np.float64)
    out[:, n == 0] = np.nan
    return out


@dataclass(frozen=True)
class KeypointMetrics:
    """Per-keypoint accuracy.

    Attributes
    ----------
    keypoints : tuple of str (K)
    n : (K,) int64, pairs compared
    rmse : (K,) float64, px or mm
    rmse_overall : float
    pck05, pck10 : (K,) float64 or None (2D only), fraction in [0, 1]
    unit : str, "px" or "mm"
    """

    keypoints: tuple
    n: np.ndarray
    rmse: np.ndarray
    rmse_overall: float
    pck05: np.ndarray | None
    pck10: np.ndarray | None
    unit: str

    def as_dict(self) -> dict:
        """JSON-friendly dict keyed by keypoint."""
        out = {"unit": self.unit, "rmse_overall": self.rmse_overall, "keypoints": {}}
        for k, name in enumerate(self.keypoints):
            row = {"n": int(self.n[k]), "rmse": float(self.rmse[k])}
            if self.pck05 is not None:
                row["pck05"] = float(self.pck05[k])
                row["pck10"] = float(self.pck10[k])
            out["keypoints"][name] = row
        return out


def keypoint_metrics(pred, truth, keypoints, bbox_width=None) -> KeypointMetrics:
    """RMSE (and PCK@0.05/0.10 of the box width for 2D) per keypoint.

    Parameters
    ----------
    pred, truth : (..., K, 2) px or (..., K, 3) mm, NaN = missing
    keypoints : sequence of str (K)
    bbox_width : (...) float64 px, optional (2D only)
    """
    err = point_errors(pred, truth)
    per, overall = rmse(err)
    n = np.isfinite(err).reshape(-1, err.shape[-1]).sum(0)
    unit = "px" if np.shape(pred)[-1] == 2 else "mm"
    p05 = p10 = None
    if bbox_width is not None:
        p05, p10 = pck(err, bbox_width)
    return KeypointMetrics(tuple(keypoints), n, per, overall, p05, p10, unit)
