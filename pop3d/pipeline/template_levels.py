"""Template levels from the error budget: which keypoint templates are good, uncertain or refused.

A solved keypoint has a point p (body mm) and a covariance ``cov`` (3, 3) mm^2
(:func:`pop3d.pipeline.template.solve_templates`). Its error ``d = p - truth`` is
modelled as ``N(0, cov)``; the status compares it with the error budget ``E``, the
error of the 3D-POP paper's own templates against the truth (5 mm; they were used):

* ``u = sqrt(trace cov)`` (mm), the RMS 3D error expected from the solve;
* good: the 90% radius of an isotropic error with RMS u, ``1.4435 u``, within E;
* refused when ``u`` is above the refuse level (90% radius over 2 E), **or** when the
  probability that the error is larger than 2 E, ``P(|d| > 2E)`` computed exactly from
  the eigenvalues of ``cov`` (:func:`tail_probability`), is over ``max_beyond_p`` (5%).

The second refusal is the ray-geometry rule. A keypoint clicked in two views only is
fixed along its depth by the angle between the two rays; with a small angle that
direction's standard deviation is several times the other two (e.g. 2, 2, 5.5 mm at
960x540), ``u`` stays below the refuse level, yet one such template in ten is more than
2 E off. The tail probability sees the long axis; ``u`` averages it away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf, gammaincinv  # 2 gammaincinv(k/2, q) = scipy.stats.chi2.ppf(q, k), bit for bit; scipy.stats costs ~1.3 s to import

from ..errors import Pop3dError

__all__ = ["TemplateLevels", "tail_probability", "CHI2_3_90", "R90_PER_RMS", "PAPER_TEMPLATE_ERROR_MM",
           "MAX_BEYOND_P"]

CHI2_3_90 = 6.251388631170325  # chi-square, 3 dof, 90% quantile
#: 90% error radius / RMS error of an isotropic 3D Gaussian: sqrt(chi2_3(0.9) / 3) = 1.4435
R90_PER_RMS = float(np.sqrt(CHI2_3_90 / 3.0))
#: the error of the 3D-POP paper's keypoint templates against the truth (about 5 mm); they were used
PAPER_TEMPLATE_ERROR_MM = 5.0
#: largest accepted probability that a placed template is more than 2 E from the truth
MAX_BEYOND_P = 0.05


@dataclass(frozen=True)
class TemplateLevels:
    """Good and refuse levels of a keypoint template (docs/pipeline.md, "Levels from the error budget").

    Attributes
    ----------
    good_mm : float, u = sqrt(trace cov) at or below this is good (default E / 1.4435 = 3.46 mm)
    refuse_mm : float, u above this is refused (default 2 E / 1.4435 = 6.93 mm)
    beyond_mm : float, the error that must be unlikely: 2 E (default 10 mm)
    max_beyond_p : float, refused when P(|d| > beyond_mm) is above this (default 0.05)
    """

    good_mm: float = PAPER_TEMPLATE_ERROR_MM / R90_PER_RMS
    refuse_mm: float = 2.0 * PAPER_TEMPLATE_ERROR_MM / R90_PER_RMS
    beyond_mm: float = 2.0 * PAPER_TEMPLATE_ERROR_MM
    max_beyond_p: float = MAX_BEYOND_P

    def __post_init__(self):
        if not (0 < self.good_mm <= self.refuse_mm):
            raise Pop3dError(f"template levels must satisfy 0 < good <= refuse, got good {self.good_mm:g} mm, "
                             f"refuse {self.refuse_mm:g} mm")
        if not (self.beyond_mm > 0 and 0 < self.max_beyond_p <= 1):
            raise Pop3dError(f"template tail rule needs beyond_mm > 0 and 0 < max_beyond_p <= 1, got "
                             f"{self.beyond_mm:g} mm, {self.max_beyond_p:g}")

    @classmethod
    def from_budget(cls, error_mm: float = PAPER_TEMPLATE_ERROR_MM,
                    max_beyond_p: float = MAX_BEYOND_P) -> "TemplateLevels":
        """Levels for an error budget of ``error_mm`` (90% radius good up to E, refused above 2 E or when
        an error beyond 2 E has a probability over ``max_beyond_p``)."""
        e = float(error_mm)
        return cls(e / R90_PER_RMS, 2.0 * e / R90_PER_RMS, 2.0 * e, float(max_beyond_p))

    def refuses(self, u_mm, p_beyond) -> np.ndarray:
        """(...,) bool: too vague to place (``u_mm`` over the refuse level or ``p_beyond`` over its limit)."""
        return (np.asarray(u_mm) > self.refuse_mm) | (np.asarray(p_beyond) > self.max_beyond_p)

    def to_dict(self) -> dict:
        return {"good_mm": round(self.good_mm, 4), "refuse_mm": round(self.refuse_mm, 4),
                "beyond_mm": round(self.beyond_mm, 4), "max_beyond_p": self.max_beyond_p,
                "rule": "u = sqrt(trace cov); good if u <= good_mm; refused if u > refuse_mm or "
                        "P(|error| > beyond_mm) > max_beyond_p (error ~ N(0, cov)); uncertain otherwise"}


def tail_probability(cov, radius_mm: float, dof: float = np.inf, n_scale: int = 16,
                     n_nodes: int = 48) -> np.ndarray:
    """Probability that a Gaussian error ``d ~ N(0, cov)`` is longer than ``radius_mm``.

    With a finite ``dof``, ``cov``'s scale is itself an estimate (the click noise sigma^2
    from ``dof`` degrees of freedom: true cov = cov * dof / chi2_dof): the probability is
    averaged over ``n_scale`` equal-probability quantiles of that factor (the predictive
    tail; at dof 200 a session's sigma is off by 5% RMS, and sessions whose sigma came out
    low would otherwise place keypoints whose true tail is over the limit).

    In the eigenbasis of cov (eigenvalues l_j), ``d = |z| * (sqrt(l_j) n_j)`` with
    ``|z|^2 ~ chi2_3`` independent of the uniform direction n, so

        P(|d| > r) = 1 - E_n[ F3(r^2 / sum_j l_j n_j^2) ],
        F3(y) = erf(sqrt(y / 2)) - sqrt(2 y / pi) exp(-y / 2)   (the chi2_3 CDF),

    a smooth integral over one octant of the sphere, done with an ``n_nodes`` x ``n_nodes``
    Gauss-Legendre product rule in (cos theta, phi) for every keypoint and scale at once
    (converged to 1e-12 at the eigenvalue spreads of two-view keypoints; it equals Imhof's
    (1961) integral, which earlier versions summed by the trapezoid rule up to a cut-off,
    within that cut-off's 1e-7).

    Parameters
    ----------
    cov : (..., 3, 3) float64, covariance, mm^2 (NaN gives NaN)
    radius_mm : float, mm

    Returns
    -------
    (...,) float64 in [0, 1]
    """
    cov = np.asarray(cov, np.float64)
    flat = cov.reshape(-1, 3, 3)
    out = np.full(len(flat), np.nan)
    ok = np.isfinite(flat).all((1, 2))
    if ok.any():
        lam = np.clip(np.linalg.eigvalsh(flat[ok]), 0.0, None) / float(radius_mm) ** 2  # ascending
        scales = np.ones(1) if not np.isfinite(dof) or dof <= 0 else \
            dof / (2.0 * gammaincinv(dof / 2.0, (np.arange(n_scale) + 0.5) / n_scale))
        lf = lam[:, None, :] * scales[None, :, None]  # (N, S, 3)
        out[ok] = _beyond_unit(lf.reshape(-1, 3), n_nodes).reshape(len(lam), len(scales)).mean(1)
    return np.clip(out, 0.0, 1.0).reshape(cov.shape[:-2])


def _beyond_unit(lam, n_nodes: int, chunk: int = 1 << 22) -> np.ndarray:
    """(N,) P(sum_j lam_j z_j^2 > 1) for (N, 3) ascending eigenvalues lam >= 0 (already divided by r^2)."""
    x, w = np.polynomial.legendre.leggauss(n_nodes)
    ct, wt = 0.5 * (x + 1.0), 0.5 * w  # cos theta from the largest axis, over [0, 1]
    ph, wp = 0.25 * np.pi * (x + 1.0), 0.25 * np.pi * w  # phi over [0, pi/2]
    weight = np.outer(wt, wp) / (0.5 * np.pi)  # uniform on the octant (area pi / 2)
    out = np.empty(len(lam))
    step = max(1, chunk // n_nodes**2)
    for i in range(0, len(lam), step):
        lm = lam[i:i + step]
        a = lm[:, 0, None] * np.cos(ph) ** 2 + lm[:, 1, None] * np.sin(ph) ** 2  # (n, P)
        q = a[:, None, :] * (1.0 - ct**2)[None, :, None] + lm[:, 2, None, None] * (ct**2)[None, :, None]
        y = 1.0 / np.maximum(q, 1e-300)
        cdf = erf(np.sqrt(0.5 * y)) - np.sqrt(2.0 * y / np.pi) * np.exp(-0.5 * y)
        out[i:i + step] = 1.0 - np.einsum("tp,ntp->n", weight, cdf)
    return out
