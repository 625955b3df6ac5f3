"""Accuracy of the QA flags on a synthetic sequence with ground truth (``GroundTruth/``).

Unit: (video frame, bird, body part). Truth sets:

- ``corrupted``: units listed in ``GroundTruth/faults.csv`` with kind ``corrupted_pose``;
- ``faulty``: kinds ``corrupted_pose`` or ``label_swap`` (the pose is built from
  wrong markers);
- ``wrong``: ``faulty`` plus every unit whose published keypoints are more than
  ``wrong_mm`` (default 10 mm) from the true ones. The published pipeline takes
  the nearest 100 Hz mo-cap frame, so a fast head is off by up to ~30 mm at some
  frames without any listed fault; a flag there is a real annotation error.

Recall is reported on ``corrupted``; precision against ``faulty`` (strict) and
``wrong``. Groups of the reviewer flags (``QA/flags.csv``, "the annotation is
wrong here"): ``detector`` (reasons in :data:`pop3d.qa.flags.DETECTOR`),
``detector_free`` (:data:`pop3d.qa.flags.DETECTOR_FREE`) and ``combined``; and,
when its table is given, ``gesd_filter``: the paper's filter
(:data:`pop3d.qa.flags.GESD_FILTER`, ``QA/gesd_filter.csv``) with the same
measures, plus ``detector_error``: the share of its units where the annotation is
fine (not ``wrong``) and a detector gross error lies on the body part, i.e. what the
filter removes because the detector, not the annotation, was wrong.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pop3d.errors import Pop3dError

from .flags import DETECTOR, DETECTOR_FREE, GESD_FILTER

__all__ = ["GROUPS", "true_points3d", "truth_units", "flag_units", "flag_accuracy"]

GROUPS = {"detector": DETECTOR, "detector_free": DETECTOR_FREE, "combined": DETECTOR + DETECTOR_FREE}


def _unit_mask(df: pd.DataFrame, shape, birds, bodies) -> np.ndarray:
    out = np.zeros(shape, dtype=bool)
    if len(df):
        bi = {b: i for i, b in enumerate(birds)}
        ni = {n: i for i, n in enumerate(bodies)}
        f = df["frame"].to_numpy(np.int64)
        b = df["bird"].astype(str).map(bi).to_numpy()
        n = df["body_part"].astype(str).map(ni).to_numpy()
        ok = (f >= 0) & (f < shape[0]) & pd.notna(b) & pd.notna(n)
        out[f[ok], b[ok].astype(np.int64), n[ok].astype(np.int64)] = True
    return out


def true_points3d(seq) -> np.ndarray:
    """(F, B, P, 3) float64 world mm: the true points of a synthetic sequence (``GroundTruth/``)."""
    from pop3d.io.csvtable import read_table
    from pop3d.io.layout import sequence_files

    gt = Path(seq.path) / "GroundTruth"
    f = sequence_files(gt, seq.name, seq.camera_names[0])["keypoint3d"]
    if not f.exists():
        raise Pop3dError(f"{f}: ground-truth Keypoint3D not found (not a synthetic sequence?)")
    tab = read_table(f)
    F, B, P = seq.points3d.shape[:3]
    out = np.full((F, B, P, 3), np.nan)
    rows = tab.frames
    out[rows[rows < F]] = tab.values[rows < F].reshape(-1, B, P, 3)
    return out


def truth_units(seq, wrong_mm: float = 10.0) -> dict:
    """Truth masks (F, B, NB) bool: ``corrupted``, ``faulty``, ``wrong``.

    Parameters
    ----------
    seq : pop3d.sequence.Sequence, a synthetic sequence with ``GroundTruth/``
    wrong_mm : float
    """
    path = Path(seq.path) / "GroundTruth" / "faults.csv"
    if not path.exists():
        raise Pop3dError(f"{path}: no ground truth (make one with pop3d synth)")
    faults = pd.read_csv(path, dtype={"bird": str})
    bodies = [b.prefix for b in seq.species.bodies]
    shape = (seq.n_frames, len(seq.birds), len(bodies))
    corrupted = _unit_mask(faults[faults["kind"] == "corrupted_pose"], shape, seq.birds, bodies)
    faulty = _unit_mask(faults[faults["kind"].isin(["corrupted_pose", "label_swap"])], shape,
                        seq.birds, bodies)
    true3 = true_points3d(seq)
    kp = seq.species.keypoint_point_index
    err = np.linalg.norm(seq.points3d[:, :, kp] - true3[:, :, kp], axis=-1)      # (F, B, K)
    kb = np.asarray(seq.species.keypoint_body)
    off = np.stack([np.nanmax(np.where(np.isfinite(err[..., kb == n]), err[..., kb == n], 0.0), axis=-1)
                    for n in range(len(bodies))], axis=-1) > wrong_mm
    return {"corrupted": corrupted, "faulty": faulty, "wrong": faulty | off}


def flag_units(flags: pd.DataFrame, reasons, shape, birds, bodies) -> np.ndarray:
    """(F, B, NB) bool: units flagged for any of ``reasons``."""
    return _unit_mask(flags[flags["reason"].isin(list(reasons))], shape, birds, bodies)


def _detector_gross(seq, shape, gross=None) -> np.ndarray | None:
    """(F, B, NB) bool: a simulated detector gross error on the body part in some camera."""
    path = Path(seq.path) / "GroundTruth" / "predictions_truth.npz"
    if gross is None and path.exists():
        with np.load(path, allow_pickle=False) as z:
            gross = z["gross"] if "gross" in z else None
    if gross is None:
        return None
    g = np.asarray(gross, bool).any(0)                                           # (F, B, K)
    kb = np.asarray(seq.species.keypoint_body)
    out = np.stack([g[..., kb == n].any(-1) for n in range(shape[2])], -1)
    return out[:shape[0]] if out.shape == shape else None


def _measures(m, truth) -> dict:
    n = int(m.sum())
    return {"flagged": n,
            "recall_corrupted": float((m & truth["corrupted"]).sum() / max(truth["corrupted"].sum(), 1)),
            "recall_wrong": float((m & truth["wrong"]).sum() / max(truth["wrong"].sum(), 1)),
            "precision_faulty": float((m & truth["faulty"]).sum() / n) if n else float("nan"),
            "precision_wrong": float((m & truth["wrong"]).sum() / n) if n else float("nan")}


def flag_accuracy(seq, flags: pd.DataFrame, wrong_mm: float = 10.0,
                  filter_flags: pd.DataFrame | None = None, detector_gross=None) -> dict:
    """Recall on corrupted poses and precision per group of reasons.

    Parameters
    ----------
    seq : pop3d.sequence.Sequence, synthetic (``GroundTruth/``), with the points QA checked
    flags : the reviewer flags (``QA/flags.csv``)
    filter_flags : the paper's GESD filter (``QA/gesd_filter.csv``), optional
    detector_gross : (C, F, B, K) bool, optional, the detector's gross errors
        (default: ``GroundTruth/predictions_truth.npz``)

    Returns
    -------
    dict group -> {"flagged", "recall_corrupted", "recall_wrong", "precision_faulty",
    "precision_wrong"},
    plus "n_corrupted", "n_faulty", "n_wrong"; with ``filter_flags`` also "gesd_filter"
    (the same, plus "detector_error": share of its units on fine annotations with a
    detector gross error, NaN when unknown)
    """
    truth = truth_units(seq, wrong_mm)
    bodies = [b.prefix for b in seq.species.bodies]
    shape = truth["corrupted"].shape
    out = {f"n_{k}": int(v.sum()) for k, v in truth.items()}
    for group, reasons in GROUPS.items():
        out[group] = _measures(flag_units(flags, reasons, shape, seq.birds, bodies), truth)
    if filter_flags is not None:
        m = flag_units(filter_flags, GESD_FILTER, shape, seq.birds, bodies)
        res = _measures(m, truth)
        gross = _detector_gross(seq, shape, detector_gross)
        n = res["flagged"]
        res["detector_error"] = (float((m & ~truth["wrong"] & gross).sum() / n)
                                 if n and gross is not None else float("nan"))
        out["gesd_filter"] = res
    return out
