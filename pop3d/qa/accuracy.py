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
``wrong``. Groups: ``detector`` (reasons in :data:`pop3d.qa.flags.DETECTOR`),
``detector_free`` (:data:`pop3d.qa.flags.DETECTOR_FREE`) and ``combined``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pop3d.errors import Pop3dError

from .flags import DETECTOR, DETECTOR_FREE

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


def flag_accuracy(seq, flags: pd.DataFrame, wrong_mm: float = 10.0) -> dict:
    """Recall on corrupted poses and precision per group of reasons.

    Returns
    -------
    dict group -> {"flagged", "recall_corrupted", "precision_faulty", "precision_wrong"},
    plus "n_corrupted", "n_faulty", "n_wrong"
    """
    truth = truth_units(seq, wrong_mm)
    bodies = [b.prefix for b in seq.species.bodies]
    shape = truth["corrupted"].shape
    out = {f"n_{k}": int(v.sum()) for k, v in truth.items()}
    for group, reasons in GROUPS.items():
        m = flag_units(flags, reasons, shape, seq.birds, bodies)
        n = int(m.sum())
        out[group] = {
            "flagged": n,
            "recall_corrupted": float((m & truth["corrupted"]).sum() / max(truth["corrupted"].sum(), 1)),
            "precision_faulty": float((m & truth["faulty"]).sum() / n) if n else float("nan"),
            "precision_wrong": float((m & truth["wrong"]).sum() / n) if n else float("nan"),
        }
    return out
