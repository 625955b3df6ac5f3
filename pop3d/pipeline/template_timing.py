"""The time offset's share of a keypoint template's uncertainty.

The video -> mo-cap time map has one offset ``delta`` (mo-cap frames) that
``pop3d template`` estimates from the same clicks
(:func:`pop3d.pipeline.steps.estimate_time_offset`). A wrong offset moves every
body pose along its motion; when the bird moves steadily over the annotated
frames the templates absorb most of that shift, the clicks still agree, and the
templates are off by several mm with a covariance that does not know it (seen in
the issue 12 sessions: offsets 2-6 frames off, keypoints 8-11 mm off at 4-6
standard deviations).

So ``delta`` is treated as what it is, one more unknown shared by every keypoint of
every bird. Linearised at the solution, with ``a = dr/d delta = J_x (dR p + dt)``
per click (``dR``, ``dt`` the pose change per mo-cap frame of offset), the joint
GLS normal matrix of (p_1, ..., p_M, delta) has blocks ``H_m`` (3, 3),
``h_m = sum J_p' W a`` (3,) and ``c_m = sum a' W a``. Eliminating the points gives the
offset's information and, back-substituted, each point's extra covariance:

    var(delta) = 1 / (sum_m (c_m - h_m' H_m^-1 h_m) + 1 / prior_var)
    cov(p_m)   = H_m^-1 + var(delta) g_m g_m',   g_m = H_m^-1 h_m (mm per frame)

``prior_var`` is the variance of a uniform offset over the search range (+-span:
``span^2 / 3``): the search cannot return anything outside it.

The linearisation sees only the curvature at the chosen offset. The search's
chi-square profile (p re-solved at every offset) can be flat over several frames or
have two minima (seen: minima at -1.0 and +2.75 frames, 0.4 apart in chi-square, the
truth +2.2); the linearised sd then says 0.4 frames where the offset is off by 3.
So when the profile is known, the offset's spread is also taken from it, as the
root mean square distance from the chosen offset under the profile likelihood
(:func:`profile_sd`), and the larger of the two is used.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pose_rate", "profile_sd", "offset_terms", "long_axis_cause", "OffsetShare", "offset_share"]


def pose_rate(poses_at, offset: float, h: float = 0.5):
    """Pose change per mo-cap frame of time offset, by central differences.

    Parameters
    ----------
    poses_at : callable(offset) -> PoseSeries at the annotated frames (R (Fa, B, NB, 3, 3), t (Fa, B, NB, 3))
    offset : float, mo-cap frames
    h : float, half step, mo-cap frames

    Returns
    -------
    dR : (Fa, B, NB, 3, 3) float64, per mo-cap frame; 0 where a pose is missing
    dt : (Fa, B, NB, 3) float64, mm per mo-cap frame; 0 where a pose is missing
    """
    a, b = poses_at(offset + h), poses_at(offset - h)
    dR = np.nan_to_num((a.R - b.R) / (2 * h), nan=0.0, posinf=0.0, neginf=0.0)
    dt = np.nan_to_num((a.t - b.t) / (2 * h), nan=0.0, posinf=0.0, neginf=0.0)
    return dR, dt


def profile_sd(grid, chi2, offset: float) -> float:
    """Root mean square distance of the offset from ``offset`` under the profile likelihood.

    ``w(d) = exp(-(chi2(d) - min chi2) / 2)`` on the search grid (flat prior over the grid):
    ``sqrt(sum w (d - offset)^2 / sum w)``, mo-cap frames; NaN without a usable profile.

    Parameters
    ----------
    grid : (G,) float, offsets tried, mo-cap frames
    chi2 : (G,) float, the template solve's total chi-square at each (NaN allowed)
    offset : float, the chosen offset, mo-cap frames
    """
    g, c = np.asarray(grid, np.float64), np.asarray(chi2, np.float64)
    ok = np.isfinite(g) & np.isfinite(c)
    if ok.sum() < 3:
        return float("nan")
    w = np.exp(-(c[ok] - c[ok].min()) / 2.0)
    return float(np.sqrt((w * (g[ok] - offset) ** 2).sum() / w.sum()))


def offset_terms(poses_at, offset: float, curve) -> dict:
    """Keyword arguments of :func:`~pop3d.pipeline.template.solve_templates` for the offset's share.

    ``curve``: None (no share: the offset search's own solves), or the search's record
    ``{"grid": [...], "chi2": [...]}`` (empty when the offset was given, not searched: then the
    linearised spread only, no prior).
    """
    if curve is None:
        return {}
    grid = np.asarray(curve.get("grid") or [], np.float64)
    searched = len(grid) >= 3
    return {"pose_rate": pose_rate(poses_at, offset),
            "offset_prior_sd": float(np.ptp(grid) / 2 / np.sqrt(3)) if searched else np.inf,
            "offset_sd": profile_sd(grid, curve["chi2"], offset) if searched else 0.0}


def long_axis_cause(share, m: int, long_axis_mm: float) -> tuple[str, str]:
    """(cause, advice) of point ``m``'s long covariance axis, for its refusal message: the time offset
    when its share (``sd_frames * |gain|``) is most of the long axis, else the ray geometry."""
    t_mm = 0.0 if share is None else share.sd_frames * float(np.linalg.norm(share.gain[m]))
    if t_mm**2 > 0.5 * long_axis_mm**2:
        return (f"the video/mo-cap time offset is uncertain by {share.sd_frames:.1f} mo-cap frames, which alone "
                f"moves it {t_mm:.1f} mm", "click frames where the bird moves differently")
    return "rays at a small angle", "click it in a view at a wider angle"


class OffsetShare:
    """The offset's share of the template covariance.

    Attributes
    ----------
    sd_frames : float, standard deviation of the time offset, mo-cap frames
    gain : (M, 3) float64, template shift per mo-cap frame of offset, mm
    cov_add : (M, 3, 3) float64, var(delta) gain gain', mm^2
    """

    def __init__(self, sd_frames: float, gain: np.ndarray):
        self.sd_frames = float(sd_frames)
        self.gain = gain
        self.cov_add = self.sd_frames**2 * np.einsum("mi,mj->mij", gain, gain)


def offset_share(H, Jf, W, R, dR, dt, p, used, fixed, prior_sd: float, floor_sd: float = 0.0) -> OffsetShare:
    """Linearised offset variance and each point's extra covariance (module docstring).

    Parameters
    ----------
    H : (M, 3, 3) float64, GLS normal matrix of each point, mm^-2
    Jf : (M, Fa, 2C, 3) float64, d(px)/d(world mm), zero where not observed
    W : (M, Fa, 2C, 2C) float64, GLS weights, px^-2
    R : (M, Fa, 3, 3) float64, body -> world rotation
    dR : (M, Fa, 3, 3), dt : (M, Fa, 3) float64, pose change per mo-cap frame of offset
    p : (M, 3) float64, body mm
    used : (M, Fa, C) bool, clicks used
    fixed : (M,) bool, points whose H is well conditioned (the others carry no offset information)
    prior_sd : float, mo-cap frames (``inf``: no prior)
    floor_sd : float, mo-cap frames, a spread known otherwise (:func:`profile_sd`): the larger is used
    """
    od = np.repeat(used, 2, axis=2)
    Xd = np.einsum("mfij,mj->mfi", dR, p) + dt  # world mm per frame
    a = np.where(od, np.einsum("mfai,mfi->mfa", Jf, Xd), 0.0)  # px per frame
    Jp = np.where(od[..., None], Jf @ R, 0.0)
    Wa = np.einsum("mfab,mfb->mfa", W, a)
    h = np.einsum("mfai,mfa->mi", Jp, Wa)
    c = np.einsum("mfa,mfa->m", a, Wa)
    gain = np.zeros_like(p)
    gain[fixed] = np.linalg.solve(H[fixed], h[fixed][..., None])[..., 0]
    info = float((c[fixed] - np.einsum("mi,mi->m", h[fixed], gain[fixed])).sum())
    prior = 0.0 if not np.isfinite(prior_sd) else 1.0 / float(prior_sd) ** 2
    total = max(info, 0.0) + prior
    sd = np.sqrt(1.0 / total) if total > 0 else np.inf
    sd = max(sd if np.isfinite(sd) else 1e6, floor_sd if np.isfinite(floor_sd) else 0.0)
    return OffsetShare(sd, gain)
