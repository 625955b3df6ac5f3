"""Frame sampling: K random frames (seeded) or K frames stratified over pose variation.

Both work per sequence, over the frames that survived the exclusion rules, and
are seeded from ``(seed, sequence name)`` so adding a sequence to an export does
not change what is drawn from the others.

Stratified sampling describes each bird instance by its pose: the 3D keypoints
relative to their centroid, rotated about the vertical so that the direction
from the first rigid body to the second (pigeon: backpack -> head) points along
+x, and divided by the bird's size. K-means (k = K) on these descriptors groups
similar poses; the instance nearest each cluster centre gives one frame, so
rare poses are as likely to be drawn as common ones. Only keypoints present in
at least half of the instances describe a pose (a keypoint never placed does
not turn the sampling random). Missing slots (several centres in one frame) are
filled at random.
"""

from __future__ import annotations

import warnings
import zlib

import numpy as np

__all__ = ["pose_descriptors", "sample_frames", "sequence_rng"]


def sequence_rng(seed: int, name: str) -> np.random.Generator:
    """Random generator seeded by the export seed and the sequence name."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


def sample_frames(src, rows, keep, opt, si: int = 0) -> np.ndarray:
    """Pick frame rows of one source.

    Parameters
    ----------
    src : ExportSource
    rows : (N,) int, candidate rows (frames with at least one kept instance).
    keep : (C, F, B) bool, kept instances.
    opt : SelectOptions (``n_random`` or ``n_stratified``, ``seed``).

    Returns
    -------
    (n,) int, sorted chosen rows, n = min(K, N).
    """
    rng = sequence_rng(opt.seed, src.name)
    k = int(opt.n_stratified or opt.n_random)
    if rows.size <= k:
        return rows
    if opt.n_stratified and src.points3d is not None:
        return _stratified(src, rows, keep, k, rng)
    return np.sort(rng.choice(rows, size=k, replace=False))


def pose_descriptors(points3d, keypoint_body) -> np.ndarray:
    """Yaw- and scale-normalised pose of every bird instance.

    Parameters
    ----------
    points3d : (N, K, 3) float64, world mm; NaN = missing.
    keypoint_body : (K,) int, rigid body of each keypoint.

    Returns
    -------
    (N, 3 K) float64; rows with a NaN keypoint are NaN.
    """
    p = np.asarray(points3d, dtype=np.float64)
    c = p.mean(axis=1, keepdims=True)
    q = p - c
    body = np.asarray(keypoint_body)
    if (body == 0).any() and (body == 1).any():
        fwd = p[:, body == 1].mean(axis=1) - p[:, body == 0].mean(axis=1)
    else:
        fwd = q[:, 0]
    yaw = np.arctan2(fwd[:, 1], fwd[:, 0])
    cs, sn = np.cos(-yaw), np.sin(-yaw)
    x = q[..., 0] * cs[:, None] - q[..., 1] * sn[:, None]
    y = q[..., 0] * sn[:, None] + q[..., 1] * cs[:, None]
    r = np.stack([x, y, q[..., 2]], axis=-1)
    scale = np.sqrt((r**2).sum(axis=-1).mean(axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = r / scale[:, None, None]
    return r.reshape(len(p), -1)


def _stratified(src, rows, keep, k, rng) -> np.ndarray:
    """K rows spread over pose clusters of the kept instances."""
    inst = keep[:, rows].any(axis=0)                                   # (N, B)
    ri, bi = np.nonzero(inst)
    pts = src.points3d[rows[ri], bi]                                   # (n, K, 3)
    # Describe poses by the keypoints most instances have: one keypoint that was never
    # placed (a refused template) must not make every descriptor NaN.
    cols = (~np.isnan(pts).any(axis=-1)).mean(axis=0) >= 0.5 if len(pts) else \
        np.zeros(pts.shape[1], dtype=bool)
    if cols.any():
        desc = pose_descriptors(pts[:, cols], np.asarray(src.species.keypoint_body)[cols])
        ok = ~np.isnan(desc).any(axis=1)
    else:
        desc, ok = np.zeros((len(pts), 0)), np.zeros(len(pts), dtype=bool)
    chosen: list[int] = []
    if ok.sum() >= k:
        data = desc[ok]
        seed = int(rng.integers(2**31 - 1))
        # scipy only here, for --stratified: its import is slow
        from scipy.cluster.vq import kmeans2

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)      # "one of the clusters is empty"
            centres, _ = kmeans2(data, k, seed=seed, minit="++")
        d = ((data[None] - centres[:, None]) ** 2).sum(axis=-1)       # (k, n)
        nearest = np.argmin(d, axis=1)
        chosen = sorted(set(rows[ri[ok][nearest]].tolist()))
    rest = np.setdiff1d(rows, chosen)
    if len(chosen) < k:
        chosen += rng.choice(rest, size=k - len(chosen), replace=False).tolist()
    return np.sort(np.asarray(chosen, dtype=np.int64))
