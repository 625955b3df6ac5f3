"""Outlier flags per (video frame, bird, body part), each with a reason and a score.

Two views of the detector (docs/qa.md):

* reviewer flags (``QA/flags.csv``, :data:`DETECTOR`): ``detector_3d``, "the
  annotation is wrong here", tested in 3D against the triangulated predictions
  (:mod:`pop3d.qa.detector3d`);
* the paper's GESD filter (``QA/gesd_filter.csv``, :data:`GESD_FILTER`): reason
  ``detector`` below; it blanks what the detector disagrees with, whoever is wrong.

The paper's GESD filter (reason ``detector``)
    1. error e[c,f,b,k] = |prediction - propagated keypoint| (px), divided by the
       bird's size in that image (``size_px = fx * L_b / depth``, L_b the bird's
       RMS keypoint radius in mm), so near and far birds are tested alike;
    2. predictions below ``likelihood_threshold`` are not tested (see 4);
    3. GESD (:func:`pop3d.qa.gesd.gesd`) per camera and keypoint over all
       frames and birds; a body part "votes" in a camera when at least
       ``min_keypoints`` (default 2: "more than one", the paper's rule) of its
       keypoints are outliers there;
    4. cameras are combined by agreement: the body part is flagged when at least
       ``min_cameras`` (default 2) cameras vote (or all testable cameras, if
       fewer can test it). With independent detector errors of 3 % per keypoint
       a single camera votes by chance about as often as real faults occur,
       two agreeing cameras almost never do. Score: the median normalised error
       of the voting cameras (bird sizes).
    Where a posed body part cannot be tested in enough cameras because its
    predictions are unsure, it gets reason ``low_likelihood`` (score: share of
    unsure keypoints) instead of silently passing.

Detector-free flags (mo-cap only)
    ``residual``: GESD per body part on the rigid-fit RMS residual (mm, score);
    ``marker_distance``: largest change of an inter-marker distance against the
    template above ``marker_distance_mm`` (label swaps, ghost markers; score mm);
    ``speed`` / ``angular_speed``: both the step into and out of a frame exceed
    ``max_speed_mm_s`` / ``max_angular_speed_deg_s`` (an isolated jump; score:
    the smaller of the two); ``gap``: no pose (score: gap length, frames).
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from .gaps import gap_runs
from .gesd import gesd
from .lastaxis import distance

__all__ = ["FlagConfig", "FLAG_COLUMNS", "DETECTOR_FREE", "DETECTOR", "GESD_FILTER", "REVIEW",
           "bird_size_px", "detector_errors", "gesd_outliers", "detector_flags", "residual_flags",
           "marker_distance_flags", "motion_flags", "gap_flags", "flag_rows"]

FLAG_COLUMNS = ["frame", "bird", "body_part", "reason", "score"]
DETECTOR_FREE = ("residual", "marker_distance", "speed", "angular_speed")
DETECTOR = ("detector_3d",)          #: reviewer flags from the detector ("the annotation is wrong")
GESD_FILTER = ("detector",)          #: the paper's GESD filter (QA/gesd_filter.csv)
REVIEW = DETECTOR + DETECTOR_FREE    #: reviewer flags that claim an annotation error


@dataclass
class FlagConfig:
    """Parameters of the flags (documented in the module docstring)."""

    alpha: float = 0.05
    max_outlier_fraction: float = 0.2
    min_keypoints: int = 2
    min_cameras: int = 2
    likelihood_threshold: float = 0.5
    residual_alpha: float = 0.05
    marker_distance_mm: float = 3.0
    max_speed_mm_s: float = 4000.0
    max_angular_speed_deg_s: float = 4000.0
    fps: float = 30.0
    detector_min_error_mm: float = 10.0
    detector_inlier_sigmas: float = 3.5
    detector_max_error_sizes: float = 3.0

    def as_dict(self) -> dict:
        return asdict(self)


def bird_size_px(points3d, cameras, keypoint_index) -> np.ndarray:
    """Size of every bird in every image: ``fx * L_b / depth``.

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing
    cameras : sequence of C pop3d.camera.Camera
    keypoint_index : (K,) int, keypoints' indices into P

    Returns
    -------
    (C, F, B) float64, px, NaN where the bird has no keypoint or is behind the camera
    """
    kp = np.asarray(points3d, dtype=np.float64)[:, :, keypoint_index]     # (F, B, K, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmean(kp, axis=2)                                  # (F, B, 3)
        radius = np.sqrt(np.nanmean(((kp - centre[:, :, None]) ** 2).sum(-1), axis=2))
        L = np.nanmedian(radius, axis=0)                                 # (B,)
    out = np.empty((len(cameras),) + centre.shape[:2])
    for c, cam in enumerate(cameras):
        z = cam.to_camera(centre)[..., 2]
        out[c] = np.where(z > 1.0, cam.K[0, 0] * L / z, np.nan)
    return out


def detector_errors(pred_px, likelihood, prop_px, size_px, threshold: float, keypoint_index=None):
    """Normalised detector errors and the unsure predictions.

    Parameters
    ----------
    pred_px, prop_px : (C, F, B, K, 2) float64, px, NaN = missing
    likelihood : (C, F, B, K) float64, NaN = missing
    size_px : (C, F, B) float64, px
    threshold : float, predictions with likelihood below it are not tested
    keypoint_index : (K,) int, optional
        ``prop_px`` is (C, F, B, P, 2), every point; these are the keypoints' (no (C, F, B, K, 2) copy)

    Returns
    -------
    err : (C, F, B, K) float64, bird sizes, NaN = not tested
    unsure : (C, F, B, K) bool, predicted and posed but below the threshold

    The cameras are computed two at a time on threads (numpy's passes release the GIL; each
    camera writes only its own slice), with the values of one camera after the other and the
    caller's floating-point error handling (``np.errstate``).
    """
    from concurrent.futures import ThreadPoolExecutor

    pred_px, prop_px = np.asarray(pred_px), np.asarray(prop_px)
    size_px, likelihood = np.asarray(size_px), np.asarray(likelihood)
    err = np.empty(pred_px.shape[:-1])
    unsure = np.empty(err.shape, bool)
    caller = np.geterr()

    def one(c: int) -> None:
        e = err[c]
        with np.errstate(**caller):
            if keypoint_index is None:
                e[...] = distance(pred_px[c], prop_px[c])            # = np.linalg.norm(...), bit for bit
            else:
                for j, k in enumerate(keypoint_index):
                    e[..., j] = distance(pred_px[c, ..., j, :], prop_px[c, ..., k, :])
            e /= size_px[c][..., None]
            unsure[c] = np.isfinite(e) & (likelihood[c] < threshold)
        e[unsure[c]] = np.nan

    with ThreadPoolExecutor(2) as pool:
        list(pool.map(one, range(err.shape[0])))
    return err, unsure


def gesd_outliers(err, alpha: float, max_fraction: float, problems: list, names=None) -> np.ndarray:
    """GESD per camera and keypoint over all frames and birds.

    The C x K series are independent: they are tested on :data:`GESD_THREADS` threads (the
    sorts and array passes release the GIL) and their problems appended in camera, keypoint
    order, so the result does not depend on the threads.

    Parameters
    ----------
    err : (C, F, B, K) float64, NaN = not tested

    Returns
    -------
    (C, F, B, K) bool
    """
    from concurrent.futures import ThreadPoolExecutor
    from itertools import repeat

    C, F, B, K = err.shape
    out = np.zeros(err.shape, dtype=bool)
    series = [(c, k) for c in range(C) for k in range(K)]
    with ThreadPoolExecutor(GESD_THREADS, thread_name_prefix="pop3d-gesd") as pool:
        found = list(pool.map(_series_outliers, (err[c, :, :, k] for c, k in series), repeat(alpha),
                              repeat(max_fraction)))
    for (c, k), (n, flat) in zip(series, found):
        if flat is not None:
            out[c, :, :, k] = flat.reshape(F, B)
        elif n:
            where = f"{names[0][c]}/{names[1][k]}" if names else f"camera {c}, keypoint {k}"
            problems.append(f"{where}: only {n} tested predictions, GESD skipped")
    return out


#: threads testing the series of :func:`gesd_outliers` at once
GESD_THREADS = 2


def _series_outliers(err, alpha: float, max_fraction: float) -> tuple[int, np.ndarray | None]:
    """One (F, B) series of :func:`gesd_outliers`: (tested values n, (F * B,) bool large-error
    outliers), the outliers None when n < 10 (GESD skipped)."""
    x = err.ravel()
    n = int(np.isfinite(x).sum())
    if n < 10:
        return n, None
    res = gesd(x, max_outliers=int(max_fraction * n), alpha=alpha)
    flat = np.zeros(x.size, dtype=bool)
    flat[res.outliers] = True
    flat &= x > np.nanmedian(x)            # two-sided test; only large errors are faults
    return n, flat


def detector_flags(err, unsure, outlier, keypoint_body, n_bodies: int, posed, cfg: FlagConfig):
    """Combine per-keypoint outliers into body-part flags by camera agreement.

    Parameters
    ----------
    err : (C, F, B, K) float64, normalised errors, NaN = not tested
    unsure : (C, F, B, K) bool
    outlier : (C, F, B, K) bool
    keypoint_body : (K,) int, body of each keypoint
    n_bodies : int, NB
    posed : (F, B, NB) bool, the body part has a pose
    cfg : FlagConfig

    Returns
    -------
    dict reason -> (mask (F, B, NB) bool, score (F, B, NB) float64)

    Every value is per frame: the frames are combined :data:`COMBINE_FRAMES` at a time, so
    the (C, F, B, ...) temporaries stay small (the QA runs it beside the detector-3D test).
    """
    F, B = posed.shape[:2]
    out = {r: (np.zeros((F, B, n_bodies), bool), np.zeros((F, B, n_bodies))) for r in ("detector", "low_likelihood")}
    for s in range(0, F, COMBINE_FRAMES):
        at = slice(s, s + COMBINE_FRAMES)
        part = _combine(err[:, at], unsure[:, at], outlier[:, at], keypoint_body, n_bodies, posed[at], cfg)
        for reason, (mask, score) in part.items():
            out[reason][0][at], out[reason][1][at] = mask, score
    return out


#: frames per pass of :func:`detector_flags`
COMBINE_FRAMES = 4096


def _combine(err, unsure, outlier, keypoint_body, n_bodies: int, posed, cfg: FlagConfig):
    """:func:`detector_flags` on a block of frames (same parameters and result)."""
    onehot = (np.asarray(keypoint_body)[:, None] == np.arange(n_bodies)[None]).astype(np.int64)
    n_out = _per_body(outlier, keypoint_body, n_bodies)
    n_tested = _per_body(np.isfinite(err), keypoint_body, n_bodies)
    n_unsure = _per_body(unsure, keypoint_body, n_bodies)
    per_body = np.einsum("kn->n", onehot)
    vote = n_out >= cfg.min_keypoints
    testable = n_tested >= cfg.min_keypoints
    votes, n_testable = vote.sum(0), testable.sum(0)
    need = np.maximum(np.minimum(cfg.min_cameras, n_testable), 1)
    flagged = (votes >= need) & (votes > 0) & posed
    body_err = _body_median(err, onehot)                                   # (C, F, B, NB)
    score = _nanmedian_small(np.where(vote, body_err, np.nan), axis=0)
    low = posed & (n_testable < cfg.min_cameras) & ((n_unsure >= cfg.min_keypoints).any(0))
    low_score = n_unsure.sum(0) / np.maximum(per_body * err.shape[0], 1)
    return {"detector": (flagged, np.nan_to_num(score)), "low_likelihood": (low & ~flagged, low_score)}


def _per_body(mask, keypoint_body, n_bodies: int) -> np.ndarray:
    """(..., NB) int64 count of each body's keypoints set in ``mask`` (..., K) bool, a keypoint at
    a time (an integer ``einsum`` with a one-hot matrix, the same counts, is several times slower)."""
    out = np.zeros(mask.shape[:-1] + (n_bodies,), np.int64)
    for k, n in enumerate(np.asarray(keypoint_body)):
        out[..., n] += mask[..., k]
    return out


def _nanmedian_small(x, axis: int) -> np.ndarray:
    """Median ignoring NaN along a short axis (NaN where all are NaN); much faster than
    ``np.nanmedian`` for axes of a few elements. Warns of nothing (floating-point errors are
    ignored with ``np.errstate``, which is per thread), so threads may call it."""
    x = np.sort(np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1), axis=-1)   # NaN last
    n = np.isfinite(x).sum(-1)
    lo = np.take_along_axis(x, np.maximum((n - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = np.take_along_axis(x, np.maximum(n // 2, 0)[..., None], -1)[..., 0]
    with np.errstate(all="ignore"):
        return np.where(n > 0, 0.5 * (lo + np.where(n > 1, hi, lo)), np.nan)


def _body_median(err, onehot):
    """(C, F, B, NB) median normalised error over each body's tested keypoints."""
    out = [_nanmedian_small(err[..., onehot[:, n] == 1], axis=-1) for n in range(onehot.shape[1])]
    return np.stack(out, axis=-1)


def residual_flags(residual, alpha: float, max_fraction: float, problems: list):
    """GESD per body part on rigid-fit residuals.

    Parameters
    ----------
    residual : (F, B, NB) float64, RMS marker residual, mm, NaN = no fit

    Returns
    -------
    mask (F, B, NB) bool, score (F, B, NB) float64 mm
    """
    F, B, NB = residual.shape
    mask = np.zeros(residual.shape, dtype=bool)
    for n in range(NB):
        x = residual[:, :, n].ravel()
        m = int(np.isfinite(x).sum())
        if m < 10:
            problems.append(f"body part {n}: only {m} fitted frames, residual test skipped")
            continue
        res = gesd(x, max_outliers=int(max_fraction * m), alpha=alpha)
        flat = np.zeros(F * B, dtype=bool)
        flat[res.outliers] = True
        # GESD is two-sided; only unusually *large* residuals are faults
        flat &= x > np.nanmedian(x)
        mask[:, :, n] = flat.reshape(F, B)
    return mask, np.nan_to_num(residual)


def marker_distance_flags(deviation, threshold_mm: float):
    """Flag frames whose inter-marker distances differ from the template.

    Parameters
    ----------
    deviation : (F, B, NB) float64, largest |distance - template distance|, mm

    Returns
    -------
    mask (F, B, NB) bool, score (F, B, NB) float64 mm
    """
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(deviation) > threshold_mm, np.nan_to_num(deviation)


def _spike(step):
    """(F, ...) smaller of the step into and out of each frame (NaN at the ends)."""
    into = np.concatenate([np.full((1,) + step.shape[1:], np.nan), step], axis=0)
    out = np.concatenate([step, np.full((1,) + step.shape[1:], np.nan)], axis=0)
    return np.minimum(into, out)


def _body_frames(body):
    """(F, B, 3, 3) orthonormal frames (columns) from a body's first three points (NaN if missing).

    The published points are rigid-body fits, so the frame turns exactly with the body.
    """
    a = body[:, :, 1] - body[:, :, 0]
    b = body[:, :, 2] - body[:, :, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        e1 = a / np.linalg.norm(a, axis=-1, keepdims=True)
        e3 = np.cross(a, b)
        e3 /= np.linalg.norm(e3, axis=-1, keepdims=True)
    return np.stack([e1, np.cross(e3, e1), e3], axis=-1)


def motion_flags(points3d, species, cfg: FlagConfig):
    """Implausible speed and angular speed (isolated jumps) per body part.

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing
    species : pop3d.species.Species

    Returns
    -------
    dict reason -> (mask (F, B, NB), score (F, B, NB)); speed mm/s, angular speed deg/s
    """
    pts = np.asarray(points3d, dtype=np.float64)
    F, B = pts.shape[:2]
    NB = len(species.bodies)
    speed = np.full((F, B, NB), np.nan)
    ang = np.full((F, B, NB), np.nan)
    if F < 3:
        return {"speed": (np.zeros((F, B, NB), bool), np.zeros((F, B, NB))),
                "angular_speed": (np.zeros((F, B, NB), bool), np.zeros((F, B, NB)))}
    for n in range(NB):
        body = pts[:, :, species.body_point_index(n)]                        # (F, B, Pn, 3)
        step = np.linalg.norm(np.diff(body.mean(2), axis=0), axis=-1) * cfg.fps
        speed[:, :, n] = _spike(step)
        frame = _body_frames(body)                                           # (F, B, 3, 3)
        rel = np.einsum("fbji,fbjk->fbik", frame[:-1], frame[1:])
        cosang = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
        ang[:, :, n] = _spike(np.degrees(np.arccos(cosang)) * cfg.fps)
    with np.errstate(invalid="ignore"):
        return {"speed": (speed > cfg.max_speed_mm_s, np.nan_to_num(speed)),
                "angular_speed": (ang > cfg.max_angular_speed_deg_s, np.nan_to_num(ang))}


def gap_flags(missing):
    """Frames without a pose, scored by the length of their gap.

    Parameters
    ----------
    missing : (F, B, NB) bool

    Returns
    -------
    mask (F, B, NB) bool, score (F, B, NB) float64 frames
    """
    F = missing.shape[0]
    score = np.zeros(missing.shape)
    flat = score.reshape(F, -1)
    series, start, length = gap_runs(missing)
    for s, a, n in zip(series, start, length):
        flat[a:a + n, s] = n
    return np.asarray(missing, dtype=bool), score


def flag_rows(flags: dict, birds, bodies) -> pd.DataFrame:
    """Long table, one row per flagged (frame, bird, body part, reason).

    Parameters
    ----------
    flags : dict reason -> (mask (F, B, NB) bool, score (F, B, NB) float64)
    birds, bodies : sequence of str (B), (NB) body prefixes
    """
    parts = []
    for reason, (mask, score) in flags.items():
        f, b, n = np.nonzero(mask)
        parts.append(pd.DataFrame({"frame": f.astype(np.int64), "bird": np.asarray(birds, object)[b],
                                   "body_part": np.asarray(bodies, object)[n], "reason": reason,
                                   "score": np.round(score[f, b, n].astype(np.float64), 4)}))
    if not parts:
        return pd.DataFrame(columns=FLAG_COLUMNS)
    out = pd.concat(parts, ignore_index=True)
    return out.sort_values(["frame", "bird", "body_part", "reason"], kind="stable").reset_index(drop=True)
