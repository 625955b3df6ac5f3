"""Whole-sequence QA: run every flag, write ``QA/flags.csv``, filtered 2D, a JSON report and plots.

Outputs in the workspace (default ``<sequence>/POP3DAP_Data/QA/``):

- ``flags.csv``: ``frame,bird,body_part,reason,score``, one row per flagged
  (video frame, bird, body part, reason); rewritten on every run;
- ``verdicts.csv``: the user's decisions on flags; QA never reads or writes it;
- ``<trial>-CamN-Keypoint2DFiltered.csv``: the propagated 2D with every point
  of a flagged body part blanked (reasons in ``FILTER_REASONS``);
- ``qa_report.json`` and ``qa_*.png`` (matplotlib, Agg backend).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pop3d.atomic import atomic_write

from .flags import (FLAG_COLUMNS, FlagConfig, bird_size_px, consensus_flags, detector_errors,
                    detector_flags,
                    flag_rows, gap_flags, gesd_outliers, marker_distance_flags, motion_flags,
                    residual_flags)
from .gaps import body_missing, gap_statistics

__all__ = ["QaResult", "FILTER_REASONS", "run_qa", "write_qa", "filtered_points2d"]

#: reasons whose body parts are blanked in Keypoint2DFiltered
FILTER_REASONS = ("detector", "detector_consensus", "residual", "marker_distance", "speed", "angular_speed")


@dataclass
class QaResult:
    """Everything one QA run found.

    Attributes
    ----------
    flags : pandas.DataFrame, columns ``FLAG_COLUMNS``
    masks : dict reason -> (F, B, NB) bool
    errors : (C, F, B, K) float64 or None, normalised detector errors (bird sizes)
    summary : dict, JSON-ready
    problems : list of str
    """

    flags: pd.DataFrame
    masks: dict
    errors: np.ndarray | None
    summary: dict
    problems: list = field(default_factory=list)


def run_qa(seq, predictions=None, mocap=None, cfg: FlagConfig | None = None) -> QaResult:
    """Run the detector, detector-free and gap flags on one sequence.

    Parameters
    ----------
    seq : pop3d.sequence.Sequence
    predictions : pop3d.qa.predictions.Predictions, optional
        Without it, only detector-free and gap flags are computed.
    mocap : pop3d.qa.mocapqa.MocapQuality, optional
        Rigid-fit residuals and marker distances; without it those flags are skipped.
    cfg : FlagConfig, optional
    """
    cfg = cfg or FlagConfig()
    t0 = time.perf_counter()
    sp = seq.species
    bodies = [b.prefix for b in sp.bodies]
    missing = body_missing(seq.points3d, sp)
    posed = ~missing
    problems = []
    flags, errors = {}, None
    if predictions is not None:
        kp = sp.keypoint_point_index
        size = bird_size_px(seq.points3d, seq.cameras, kp)
        errors, unsure = detector_errors(predictions.points_px, predictions.likelihood,
                                         seq.points2d[:, :, :, kp], size, cfg.likelihood_threshold)
        outl = gesd_outliers(errors, cfg.alpha, cfg.max_outlier_fraction, problems,
                             (seq.camera_names, sp.keypoint_names))
        flags.update(detector_flags(errors, unsure, outl, sp.keypoint_body, len(bodies), posed, cfg))
        flags["detector_consensus"] = consensus_flags(errors, sp.keypoint_body, len(bodies), posed,
                                                      cfg, problems)
        problems += list(predictions.problems)
    else:
        problems.append("no predictions: detector flags skipped")
    if mocap is not None:
        flags["residual"] = residual_flags(mocap.residual, cfg.residual_alpha,
                                           cfg.max_outlier_fraction, problems)
        flags["marker_distance"] = marker_distance_flags(mocap.deviation, cfg.marker_distance_mm)
        problems += list(mocap.problems)
    else:
        problems.append("no raw mo-cap/templates (POP3DAP_Data/Data): residual and marker-distance "
                        "flags skipped")
    flags.update(motion_flags(seq.points3d, sp, cfg))
    flags["gap"] = gap_flags(missing)
    table = flag_rows(flags, seq.birds, bodies)
    masks = {r: m for r, (m, _) in flags.items()}
    summary = _summary(seq, table, masks, cfg, problems, time.perf_counter() - t0)
    if errors is not None:
        from .rigidity import rigidity_report

        summary["rigidity"] = rigidity_report(errors, sp.keypoint_names).summary(seq.birds)
    return QaResult(table, masks, errors, summary, problems)


def _summary(seq, table, masks, cfg, problems, seconds) -> dict:
    by_reason = table.groupby("reason").size().to_dict() if len(table) else {}
    stats = gap_statistics(seq.points3d, seq.species, seq.birds)
    filt = np.zeros(next(iter(masks.values())).shape, bool)
    for r in FILTER_REASONS:
        if r in masks:
            filt |= masks[r]
    return {"sequence": seq.name, "frames": int(seq.n_frames), "birds": list(seq.birds),
            "flags_by_reason": {k: int(v) for k, v in by_reason.items()},
            "filtered_units": int(filt.sum()),
            "filtered_percent": round(100.0 * float(filt.mean()), 3) if filt.size else 0.0,
            "gaps": [r for r in stats.rows() if r["bird"] == "overall"],
            "config": cfg.as_dict(), "problems": problems, "seconds": round(seconds, 3)}


def filtered_points2d(points2d, masks: dict, species) -> np.ndarray:
    """Propagated 2D with every point of a flagged body part blanked.

    Parameters
    ----------
    points2d : (C, F, B, P, 2) float64, px
    masks : dict reason -> (F, B, NB) bool
    species : pop3d.species.Species

    Returns
    -------
    (C, F, B, P, 2) float64, px, NaN = missing or filtered out
    """
    F, B, NB = next(iter(masks.values())).shape
    unit = np.zeros((F, B, NB), bool)
    for r in FILTER_REASONS:
        if r in masks:
            unit |= masks[r]
    per_point = unit[:, :, np.asarray(species.point_body)]                 # (F, B, P)
    return np.where(per_point[None, ..., None], np.nan, points2d)


def write_qa(seq, result: QaResult, workspace, plots: bool = True) -> dict:
    """Write flags.csv, the filtered 2D CSVs, the JSON report and the plots.

    Parameters
    ----------
    seq : pop3d.sequence.Sequence
    result : QaResult
    workspace : pop3d.workspace.Workspace

    Returns
    -------
    dict name -> path of every file written
    """
    from pop3d.io.csvtable import write_table
    from pop3d.io.layout import columns_2d

    out = {}
    flags_path = workspace.path("QA", "flags.csv")
    with atomic_write(flags_path, "w") as fh:
        result.flags.to_csv(fh, index=False, columns=FLAG_COLUMNS, lineterminator="\n")
    out["flags"] = flags_path
    filt = filtered_points2d(seq.points2d, result.masks, seq.species)
    cols = columns_2d(seq.birds, seq.point_names)
    for c, cam in enumerate(seq.camera_names):
        p = workspace.path("QA", f"{seq.name}-{cam}-Keypoint2DFiltered.csv")
        write_table(p, np.arange(seq.n_frames), cols, filt[c].reshape(seq.n_frames, -1))
        out[f"filtered_{cam}"] = p
    if plots:
        from .plots import write_plots
        out.update(write_plots(seq, result, workspace))
    report = dict(result.summary)
    report["files"] = {k: str(v) for k, v in out.items()}
    report["provenance"] = workspace.provenance("qa", result.summary.get("config"))
    rp = workspace.path("QA", "qa_report.json")
    with atomic_write(rp, "w") as fh:
        fh.write(json.dumps(report, indent=2, default=str) + "\n")
    out["report"] = rp
    return out
