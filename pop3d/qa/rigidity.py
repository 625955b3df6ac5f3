"""Rigidity report: does each keypoint stay where its template puts it, over the day?

The propagated keypoints assume every keypoint is rigid with its body. A keypoint
that is not (tail feathers, keel) shows a detector-vs-propagation disagreement
that is large and varies; a harness that slipped shows a *step* in time. The
report takes the normalised detector errors of :func:`pop3d.qa.flags.detector_errors`
(C, F, B, K), takes the median over cameras per frame, then the median per time
block, per bird and keypoint; :func:`suggest_split` finds the frame where
splitting a keypoint template in two reduces the squared deviation most.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .flags import _nanmedian_small

__all__ = ["RigidityReport", "rigidity_report", "suggest_split"]


@dataclass(frozen=True)
class RigidityReport:
    """Detector-vs-propagation disagreement over time.

    Attributes
    ----------
    keypoints : tuple of str (K)
    block_start : (N,) int64, first video frame of each block
    median : (N, B, K) float64, median normalised error per block (bird sizes), NaN = no data
    overall : (K,) float64, median over frames and birds of the camera-median error
    variability : (K,) float64, interquartile range of the block medians
    """

    keypoints: tuple
    block_start: np.ndarray
    median: np.ndarray
    overall: np.ndarray
    variability: np.ndarray

    def summary(self, birds) -> dict:
        """JSON-ready: per keypoint the overall median, variability and, per bird, the best split."""
        out = {}
        for k, name in enumerate(self.keypoints):
            splits = {}
            for b, bird in enumerate(birds):
                blk, gain = suggest_split(self.median[:, b, k])
                if blk is not None:
                    splits[bird] = {"frame": int(self.block_start[blk]), "gain": round(gain, 4)}
            out[name] = {"median_error": float(self.overall[k]),
                         "block_iqr": float(self.variability[k]), "best_split": splits}
        return out


#: frames per camera-median pass of :func:`rigidity_report` (bounds its copies: ~12 MB at 10 birds)
_MEDIAN_FRAMES = 4096


def rigidity_report(errors, keypoints, block_frames: int = 900) -> RigidityReport:
    """Median normalised error per time block, bird and keypoint.

    Parameters
    ----------
    errors : (C, F, B, K) float64, normalised detector errors (bird sizes), NaN = not tested
    keypoints : sequence of str (K)
    block_frames : int, frames per block (900 = 30 s at 30 fps)

    It warns of nothing and sets no warnings filter (a process-wide state), so it may run on
    a thread beside other work (:func:`pop3d.qa.report.run_qa` does); the medians are
    ``np.nanmedian``'s and the interquartile range ``np.nanpercentile``'s, bit for bit.
    """
    e = np.asarray(errors, dtype=np.float64)
    C, F, B, K = e.shape
    per_frame = np.empty((F, B, K))                       # a block of frames at a time: small copies
    for s in range(0, F, _MEDIAN_FRAMES):
        per_frame[s:s + _MEDIAN_FRAMES] = _nanmedian_small(e[:, s:s + _MEDIAN_FRAMES], axis=0)
    starts = np.arange(0, F, block_frames)
    med = np.reshape([_nanmedian0(per_frame[s:s + block_frames]) for s in starts], (-1, B, K))
    rows = per_frame.reshape(-1, K)
    overall = np.array([_nanmedian0(rows[:, k]) for k in range(K)]).reshape(K)
    blocks = med.reshape(-1, K)
    seen = (~np.isnan(blocks)).any(0)                        # nanpercentile warns on the others
    q = np.full((2, K), np.nan)
    with np.errstate(all="ignore"):
        q[:, seen] = np.nanpercentile(blocks[:, seen], [75, 25], axis=0)
    return RigidityReport(tuple(keypoints), starts.astype(np.int64), med, overall, q[0] - q[1])


def _nanmedian0(x) -> np.ndarray:
    """``np.nanmedian(x, axis=0)`` for (n, ...) float64, bit for bit (NaN missing, infinities
    kept, NaN where all are NaN), by one sort; without nanmedian's warning or its copy per column."""
    if len(x) == 0:
        return np.full(np.shape(x)[1:], np.nan)
    s = np.sort(x, axis=0)                                                   # NaN last
    n = (~np.isnan(s)).sum(0)
    lo = np.take_along_axis(s, np.maximum((n - 1) // 2, 0)[None], 0)[0]
    hi = np.take_along_axis(s, (n // 2)[None], 0)[0]
    with np.errstate(all="ignore"):                                          # inf - inf
        return np.where(n > 0, np.where(n % 2 == 1, lo, (lo + hi) / 2), np.nan)


def suggest_split(series) -> tuple[int | None, float]:
    """Best single split of a series into two constant segments.

    Parameters
    ----------
    series : (N,) float64, NaN ignored

    Returns
    -------
    index : int or None
        First element of the second segment (None with fewer than 4 finite values).
    gain : float
        Share of the total squared deviation removed by the split (0-1).
    """
    x = np.asarray(series, dtype=np.float64)
    idx = np.flatnonzero(np.isfinite(x))
    if idx.size < 4:
        return None, 0.0
    v = x[idx]
    total = float(((v - v.mean()) ** 2).sum())
    if total <= 0:
        return None, 0.0
    n = np.arange(1, v.size)
    c1 = np.cumsum(v)[:-1]
    c2 = v.sum() - c1
    # SSE of two segments = total - (gain term); maximise n1 n2 / N (mean1 - mean2)^2
    m1, m2 = c1 / n, c2 / (v.size - n)
    between = n * (v.size - n) / v.size * (m1 - m2) ** 2
    j = int(np.argmax(between[1:-1])) + 1 if v.size > 3 else int(np.argmax(between))
    return int(idx[j + 1]), float(between[j] / total)
