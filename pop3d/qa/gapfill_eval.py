"""The paper's gap-fill evaluation: remove mo-cap in random gaps, fill, compare.

Protocol (``mode="paper"``): for every bird, 25 % of the video frames are
removed in gaps of 30-90 frames (1-3 s at 30 fps), drawn with a seeded
generator, non-overlapping, never touching the first or last frame (so every
gap has mo-cap on both sides). ``mode="reference"`` reproduces the released
script instead: ``int(0.3 N / 30)`` times a random start in [0, N] and 31 rows
blanked from there (overlaps and truncation allowed).

Each gap is filled with every method (:func:`pop3d.qa.gaps.fill_gaps`):
linear, cubic spline and hybrid (the detector's predictions triangulated in
the removed frames, smoothed and offset-corrected with the neighbouring
mo-cap). The error of a keypoint is its Euclidean distance (mm) to the removed
mo-cap value; RMSE per keypoint and method over all removed frames that had
mo-cap, in the paper's table shape (keypoints x methods).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_dilation

from pop3d.errors import EmptyResultError, Pop3dError

from .gaps import fill_gaps

__all__ = ["SequenceTooShort", "GapfillEval",
           "paper_gaps", "reference_gaps", "removed_pairs", "triangulate_predictions", "detection_views",
           "triangulate_views", "evaluate_gapfill"]

METHODS = ("linear", "spline", "hybrid")


class SequenceTooShort(EmptyResultError):
    """The sequence has too few frames for the evaluation's gaps (exit 4; ``pop3d batch`` skips it)."""


def paper_gaps(n_frames: int, rng, fraction: float = 0.25, min_len: int = 30,
               max_len: int = 90) -> np.ndarray:
    """(F,) bool: non-overlapping random gaps covering ``fraction`` of the frames.

    Lengths are uniform in [min_len, max_len]; the last one is shortened (not
    below ``min_len``) to hit the target; gaps are separated by >= 1 frame and
    never touch frame 0 or F - 1.
    """
    target = int(round(fraction * n_frames))
    if target < min_len:
        raise SequenceTooShort(f"gap-fill evaluation: {n_frames} frames are too few for {fraction:.0%} "
                         f"in gaps of {min_len}-{max_len} frames")
    lengths = []
    while sum(lengths) < target:
        lengths.append(int(rng.integers(min_len, max_len + 1)))
    if lengths and sum(lengths) > target:
        lengths[-1] = max(min_len, lengths[-1] - (sum(lengths) - target))
    free = n_frames - sum(lengths) - (len(lengths) + 1)
    if not lengths or free < 0:
        raise SequenceTooShort(f"gap-fill evaluation: {n_frames} frames are too few for {fraction:.0%} "
                         f"in gaps of {min_len}-{max_len} frames")
    cuts = np.sort(rng.integers(0, free + 1, len(lengths) + 1))
    slack = np.diff(np.r_[0, cuts[:-1], free])                    # extra frames before each gap
    out = np.zeros(n_frames, bool)
    pos = 0
    for extra, n in zip(slack, lengths):
        pos += 1 + int(extra)
        out[pos:pos + n] = True
        pos += n
    return out


def reference_gaps(n_frames: int, rng, fraction: float = 0.3, length: int = 31) -> np.ndarray:
    """(F,) bool: the released script's gaps (random starts, ``length`` rows each)."""
    out = np.zeros(n_frames, bool)
    for start in rng.integers(0, n_frames + 1, int(fraction * n_frames / (length - 1))):
        out[start:start + length] = True
    return out


def triangulate_predictions(pred_px, likelihood, cameras, mask, threshold: float = 0.5) -> np.ndarray:
    """Triangulate detector keypoints in the masked (frame, bird) pairs.

    Parameters
    ----------
    pred_px : (C, F, B, K, 2) float64, px, NaN = missing
    likelihood : (C, F, B, K) float64
    cameras : sequence of C Camera
    mask : (F, B) bool, where to triangulate
    threshold : float, predictions below this likelihood are not used

    Returns
    -------
    (F, B, K, 3) float64, world mm, NaN elsewhere or where < 2 views agree
    """
    return triangulate_views(_masked_views(pred_px, likelihood, mask, threshold), cameras)


def _masked_views(pred_px, likelihood, mask, threshold: float) -> tuple:
    """(px (C, N, K, 2) NaN below ``threshold``, frames (N,), birds (N,), (F, B, K)) of the ``mask`` pairs."""
    C, F, B, K, _ = pred_px.shape
    f, b = np.nonzero(mask)
    px = pred_px[:, f, b]                                                 # (C, N, K, 2)
    ok = np.asarray(likelihood)[:, f, b] >= threshold
    return np.where(ok[..., None], px, np.nan), f, b, (F, B, K)


def detection_views(predictions, removed, window: int = 5, threshold: float = 0.8) -> tuple:
    """The detector views the hybrid fill triangulates, copied out of ``predictions``.

    The removed (frame, bird) pairs and ``window`` frames on each side (where the offset to
    the mo-cap is measured). A caller can drop the predictions before
    :func:`triangulate_views` (at 36,000 frames x 10 birds x 4 cameras they are ~0.3 GB; these
    views about a third of that).

    Parameters
    ----------
    predictions : pop3d.qa.predictions.Predictions
    removed : (F, B) bool, from :func:`removed_pairs`
    """
    near = binary_dilation(removed, np.ones((2 * window + 1, 1), bool))
    return _masked_views(predictions.points_px, predictions.likelihood, near, threshold)


def triangulate_views(views: tuple, cameras) -> np.ndarray:
    """(F, B, K, 3) world mm from :func:`detection_views`: NaN elsewhere or where < 2 views agree."""
    from pop3d.pipeline.triangulate import triangulate

    px, f, b, (F, B, K) = views
    C = px.shape[0]
    out = np.full((F, B, K, 3), np.nan)
    if f.size:
        X = triangulate(px.reshape(C, -1, 2), list(cameras))
        out[f, b] = X.reshape(f.size, K, 3)
    return out


def removed_pairs(n_frames: int, n_birds: int, seed: int = 0, mode: str = "paper") -> np.ndarray:
    """(F, B) bool: the (frame, bird) pairs the evaluation removes (seeded, per bird in turn)."""
    rng = np.random.default_rng(seed)
    if mode == "paper":
        return np.stack([paper_gaps(n_frames, rng) for _ in range(n_birds)], axis=1)
    if mode == "reference":
        return np.stack([reference_gaps(n_frames, rng) for _ in range(n_birds)], axis=1)
    raise Pop3dError(f"gap-fill evaluation: mode must be 'paper' or 'reference', not {mode!r}")


@dataclass
class GapfillEval:
    """Result of :func:`evaluate_gapfill`.

    Attributes
    ----------
    keypoints : tuple of str (K)
    methods : tuple of str
    rmse : (K, n_methods) float64, mm
    mean_rmse : (n_methods,) float64, mm, mean over keypoints
    n : (K,) int64, removed keypoint values with mo-cap truth
    removed_fraction : float, share of (frame, bird) pairs removed
    coverage : (K, n_methods) float64, share of removed values each method filled
    """

    keypoints: tuple
    methods: tuple
    rmse: np.ndarray
    mean_rmse: np.ndarray
    n: np.ndarray
    removed_fraction: float
    coverage: np.ndarray

    def table(self) -> str:
        """The paper's table: keypoints as rows, methods as columns (RMSE mm)."""
        head = f"{'keypoint':<18}" + "".join(f"{m:>10}" for m in self.methods)
        rows = [head]
        for k, name in enumerate(self.keypoints):
            rows.append(f"{name:<18}" + "".join(f"{v:>10.2f}" for v in self.rmse[k]))
        rows.append(f"{'mean':<18}" + "".join(f"{v:>10.2f}" for v in self.mean_rmse))
        return "\n".join(rows)

    def as_dict(self) -> dict:
        return {"methods": list(self.methods), "removed_fraction": self.removed_fraction,
                "mean_rmse_mm": dict(zip(self.methods, self.mean_rmse.tolist())),
                "rmse_mm": {k: dict(zip(self.methods, self.rmse[i].tolist()))
                            for i, k in enumerate(self.keypoints)},
                "coverage": {k: dict(zip(self.methods, self.coverage[i].tolist()))
                             for i, k in enumerate(self.keypoints)},
                "n": dict(zip(self.keypoints, self.n.tolist()))}


def evaluate_gapfill(points3d, species, predictions=None, cameras=None, seed: int = 0,
                     mode: str = "paper", methods=METHODS, likelihood_threshold: float = 0.8,
                     smooth_frames: int = 3, window: int = 5, reference=None,
                     rigid: bool = True, progress: bool = False, detections=None) -> GapfillEval:
    """Run the gap-fill evaluation on one sequence's mo-cap points.

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing (the reference)
    species : pop3d.species.Species
    predictions : pop3d.qa.predictions.Predictions, optional (needed for hybrid)
    cameras : sequence of C Camera, optional (needed for hybrid)
    seed : int
    mode : {"paper", "reference"}
    methods : sequence of method names
    likelihood_threshold : float, detector predictions below it are not triangulated
    smooth_frames, window : int, hybrid smoothing window and offset window (frames)
    reference : (F, B, P, 3) float64, optional
        What the filled values are compared with (default ``points3d``, the
        paper's protocol); e.g. a synthetic sequence's true points.
    rigid : bool
        Hybrid: fit each body rigidly to its triangulated keypoints (see ``fill_gaps``).
    progress : bool
        tqdm bar over the birds on stderr.
    detections : (F, B, K, 3) float64, optional
        Hybrid: the triangulated detections (:func:`triangulate_views` of
        :func:`detection_views` for the same ``seed``, ``mode``, ``window`` and threshold),
        instead of ``predictions`` (a caller that made them has dropped the predictions).
    """
    pts = np.asarray(points3d, dtype=np.float64)
    F, B = pts.shape[:2]
    removed = removed_pairs(F, B, seed, mode)                                       # (F, B)
    methods = tuple(methods)
    if "hybrid" in methods and detections is None and (predictions is None or cameras is None):
        raise Pop3dError("gap-fill evaluation: the hybrid method needs --predictions")
    kp = species.keypoint_point_index
    ref = pts if reference is None else np.asarray(reference, dtype=np.float64)
    tri = None
    if "hybrid" in methods:
        tri = detections if detections is not None else triangulate_views(
            detection_views(predictions, removed, window, likelihood_threshold), cameras)  # (F, B, K, 3)
    err, sel = _bird_errors(pts, ref, removed, kp, methods, tri, smooth_frames, window,
                            species if rigid else None, progress)
    K = kp.size
    rmse = np.full((K, len(methods)), np.nan)
    cover = np.zeros((K, len(methods)))
    for j in range(len(methods)):
        for k in range(K):
            e = err[j][..., k][sel[..., k]]
            have = np.isfinite(e)
            cover[k, j] = have.mean() if e.size else np.nan
            rmse[k, j] = np.sqrt(np.mean(e[have] ** 2)) if have.any() else np.nan
    return GapfillEval(tuple(species.keypoint_names), methods, rmse, np.nanmean(rmse, axis=0),
                       sel.reshape(-1, K).sum(0), float(removed.mean()), cover)


def _bird_errors(pts, ref, removed, kp, methods, tri, smooth_frames: int, window: int, species,
                 progress: bool):
    """Fill every bird's removed frames with each method, one bird at a time.

    Every fill works per point series (:func:`pop3d.qa.gaps.fill_gaps`), so a bird alone
    gives the values it gives among all birds, with a tenth of the memory at 10 birds
    (the filled copies of one bird, not of the whole (F, B, P, 3) array per method).

    Returns
    -------
    err : (M, F, B, K) float64, mm, distance of each filled keypoint to ``ref`` (NaN unfilled)
    sel : (F, B, K) bool, removed keypoint values that ``ref`` has
    """
    from ..progress import progress_bar as tqdm  # only on a terminal

    F, B = pts.shape[:2]
    P = pts.shape[2]
    err = np.full((len(methods), F, B, kp.size), np.nan)
    sel = np.zeros((F, B, kp.size), bool)
    for b in tqdm(range(B), desc="gap fill", unit="bird", file=sys.stderr, disable=not progress):
        truth = ref[:, b:b + 1][:, :, kp]                                        # (F, 1, K, 3)
        sel[:, b] = removed[:, b, None] & np.isfinite(truth[:, 0]).all(-1)
        gapped = np.where(removed[:, b:b + 1, None, None], np.nan, pts[:, b:b + 1])
        for j, m in enumerate(methods):
            tri_b = None
            if m == "hybrid":
                tri_b = np.full((F, 1, P, 3), np.nan)
                tri_b[:, :, kp] = tri[:, b:b + 1]
            res = fill_gaps(gapped, m, triangulated=tri_b, smooth_frames=smooth_frames, window=window,
                            species=species)
            err[j, :, b] = np.linalg.norm(res.points[:, :, kp] - truth, axis=-1)[:, 0]
    return err, sel
