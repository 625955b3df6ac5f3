"""Another bird's keypoints in this bird's body frame: a similarity fit on the keypoints both have.

The body-plan prior (:mod:`pop3d.pipeline.template_prior`) compares birds keypoint by
keypoint in their body frames. That needs the frames to be anatomically alike, which holds
when the mo-cap objects were defined alike (the synthetic sessions' frames, a lab's
convention), not when each object's frame is where its markers happened to be (``pop3d
assemble`` writes every ``<bird>.mp`` about its markers' centroid, axed as the world at its
calmest second; the markers sit differently on every bird so that the mo-cap tells them apart).
Then each other bird ``o`` is moved into bird ``b``'s frame of that body by the similarity
(birds differ mostly by size) that best maps ``o``'s clicks-only keypoints onto ``b``'s,
**leaving out the keypoint being predicted** (its own clicks must not pull the prior towards
themselves)::

    min over s, R, t of  sum_j e_j' S_j^-1 e_j,   e_j = p_bj - (s R p_oj + t),   S_j = C_bj + s^2 R C_oj R' + T_j

(j over the body's other keypoints fixed in both birds, at least :data:`MIN_POINTS` and not on a
line; ``T_j`` the between-bird spread when known; Gauss-Newton from the weighted Umeyama
solution). The moved point ``x = s R p_ok + t`` has the covariance ``s^2 R C_ok R' + J H^-1 J'``:
its own plus the fit's, with ``J = [-[q]x, q, I]`` (``q = s R p_ok``) its derivative in the
rotation (left-multiplied, radians), the log scale and the translation, and
``H = sum_j J_j' S_j^-1 J_j``. Tested: over 300 random pairs of birds 4% apart in size, in random
frames, with 1-2.5 mm template errors, the moved points' Mahalanobis^2 against the truth averages
3.3 (3 when calibrated; 89% inside the 90% region; 1% of the eyes get no fit, their three
others being 2.9 mm from a line).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import rodrigues_to_matrix, skew

__all__ = ["MIN_POINTS", "AlignedPoint", "aligned_point", "rigid_fit"]

#: fewest keypoints (besides the one predicted) a rigid fit between two birds' frames rests on
MIN_POINTS = 3
#: keypoints closer than this to a line (RMS about it, mm) do not fix the rotation about it: no fit
MIN_SPREAD_MM = 1.5
#: birds of a species differ by less than this in size: a fit outside it is a mistake
SCALE_RANGE = (0.67, 1.5)
#: Gauss-Newton steps after the weighted Umeyama start (kept while the cost falls)
ITERATIONS = 4


@dataclass(frozen=True)
class AlignedPoint:
    """Bird ``o``'s keypoint moved into bird ``b``'s body frame: ``mean`` (3,) body mm, ``cov`` (3, 3) mm^2."""

    mean: np.ndarray
    cov: np.ndarray


def _umeyama(src, dst, w, scaled: bool):
    """Weighted Kabsch (Umeyama with ``scaled``): s, R (3, 3), t (3,) minimising sum w_j |dst_j - s R src_j - t|^2."""
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    M = ((dst - cd) * w[:, None]).T @ (src - cs)
    U, sv, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(sv) @ D)) / float(w @ ((src - cs) ** 2).sum(1)) if scaled else 1.0
    return s, R, cd - s * R @ cs


def _jacobian(q, scaled: bool) -> np.ndarray:
    """(..., 3, 6 or 7) derivative of ``s R p + t`` (``q = s R p``) in a left rotation (rad), the log scale
    (with ``scaled``) and the translation (mm)."""
    q = np.asarray(q, np.float64)
    eye = np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3))
    return np.concatenate([-skew(q)] + ([q[..., None]] if scaled else []) + [eye], -1)


def _cost(src, dst, S, s, R, t) -> float:
    r = dst - s * src @ R.T - t
    return float(np.einsum("ni,nij,nj->", r, np.linalg.inv(S(s, R)), r))


def rigid_fit(src, dst, S, scaled: bool = True):
    """GLS similarity (``scaled``) or rigid transform from ``src`` to ``dst`` (module text).

    Parameters
    ----------
    src, dst : (N, 3) float64, body mm (N >= 3, not on a line)
    S : callable (s, R) -> (N, 3, 3) mm^2, each residual's covariance under the scale ``s`` and rotation ``R``
    scaled : bool, fit a scale too (birds differ mostly by size)

    Returns
    -------
    (s, R (3, 3), t (3,) mm, H (P, P) the normal matrix in rotation (rad), log scale and translation (mm)),
    or None when the points do not fix the transform: ``src`` within :data:`MIN_SPREAD_MM` (RMS) of a line
    (the rotation about it is free), or a scale outside :data:`SCALE_RANGE`.
    """
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    sv = np.linalg.svd(src - src.mean(0), compute_uv=False)
    if len(src) < MIN_POINTS or sv[1] / np.sqrt(len(src)) < MIN_SPREAD_MM:
        return None
    s, R, t = _umeyama(src, dst, 3.0 / np.trace(S(1.0, np.eye(3)), axis1=1, axis2=2), scaled)
    cost = _cost(src, dst, S, s, R, t)
    for _ in range(ITERATIONS):  # Gauss-Newton from the Umeyama start, kept only while the cost falls
        J, Si = _jacobian(s * src @ R.T, scaled), np.linalg.inv(S(s, R))
        JtSi = np.einsum("nki,nkl->nil", J, Si)
        step = np.linalg.solve(np.einsum("nil,nlj->ij", JtSi, J),
                               np.einsum("nil,nl->i", JtSi, dst - s * src @ R.T - t))
        s1 = s * float(np.exp(step[3])) if scaled else 1.0
        R1, t1 = rodrigues_to_matrix(step[:3]) @ R, t + step[-3:]
        c1 = _cost(src, dst, S, s1, R1, t1)
        if not c1 < cost:
            break
        s, R, t, cost = s1, R1, t1, c1
    if not SCALE_RANGE[0] <= s <= SCALE_RANGE[1]:
        return None
    J, Si = _jacobian(s * src @ R.T, scaled), np.linalg.inv(S(s, R))
    return s, R, t, np.einsum("nki,nkl,nlj->ij", J, Si, J)


def aligned_point(p, cov, have, body_keypoints, b: int, o: int, k: int, spread=None,
                  scaled: bool = True) -> AlignedPoint | None:
    """Bird ``o``'s keypoint ``k`` in bird ``b``'s frame, by a rigid fit on the body's other keypoints.

    Parameters
    ----------
    p : (B, K, 3) float64, clicks-only templates, body mm
    cov : (B, K, 3, 3) float64, mm^2
    have : (B, K) bool, points the clicks fix by themselves
    body_keypoints : (n,) int, the keypoints of ``k``'s rigid body (``k`` among them)
    spread : callable (K,) int -> (n, 3, 3) mm^2, the between-bird spread of those keypoints, optional

    Returns
    -------
    AlignedPoint, or None when fewer than :data:`MIN_POINTS` other keypoints are fixed in both birds or they
    do not fix the rotation.
    """
    js = np.array([j for j in body_keypoints if j != k and have[b, j] and have[o, j]], np.int64)
    if len(js) < MIN_POINTS or not have[o, k]:
        return None
    Cb, Co = cov[b, js], cov[o, js]
    extra = np.zeros((len(js), 3, 3)) if spread is None else spread(js)

    def S(s, R):
        return Cb + s**2 * np.einsum("ij,njk,lk->nil", R, Co, R) + extra

    fit = rigid_fit(p[o, js], p[b, js], S, scaled)
    if fit is None:
        return None
    s, R, t, H = fit
    q = s * R @ p[o, k]
    J = _jacobian(q, scaled)
    return AlignedPoint(q + t, s**2 * R @ cov[o, k] @ R.T + J @ np.linalg.solve(H, J.T))
