"""Whole-sequence QA: run every flag, write ``QA/flags.csv``, filtered 2D, a JSON report and plots.

Outputs in the workspace (default ``<sequence>/POP3DAP_Data/QA/``):

- ``flags.csv``: the reviewer flags, "the annotation is wrong here":
  ``frame,bird,body_part,reason,score``, one row per flagged (video frame, bird,
  body part, reason); rewritten on every run;
- ``gesd_filter.csv``: the paper's GESD filter (reason ``detector``), same columns:
  units where the detector disagrees with the annotation, whoever is wrong;
- ``verdicts.csv``: the user's decisions on flags; QA never reads or writes it;
- ``<trial>-CamN-Keypoint2DFiltered.csv``: the propagated 2D with every point
  of a flagged body part blanked (reasons in ``FILTER_REASONS``: the GESD filter
  and the reviewer flags except ``gap`` and ``low_likelihood``);
- ``qa_report.json`` (strict JSON: NaN written as null) and ``qa_*.png``
  (matplotlib, Agg backend).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pop3d.jsonsafe import plain

from .detector3d import annotation_test
from .flags import (FLAG_COLUMNS, FlagConfig, bird_size_px, detector_errors, detector_flags,
                    flag_rows, gap_flags, gesd_outliers, marker_distance_flags, motion_flags,
                    residual_flags)
from .gaps import body_missing, gap_statistics

__all__ = ["QaResult", "FILTER_REASONS", "run_qa", "filtered_points2d", "filtered_point_mask", "json_ready"]

#: strict JSON copy (NaN as null): the one implementation is :func:`pop3d.jsonsafe.plain`
json_ready = plain

#: reasons whose body parts are blanked in Keypoint2DFiltered
FILTER_REASONS = ("detector", "detector_3d", "residual", "marker_distance", "speed", "angular_speed")


@dataclass
class QaResult:
    """Everything one QA run found.

    Attributes
    ----------
    flags : pandas.DataFrame, columns ``FLAG_COLUMNS``: reviewer flags ("annotation wrong")
    masks : dict reason -> (F, B, NB) bool, reviewer flags
    errors : (C, F, B, K) float64 or None, normalised detector errors (bird sizes)
    summary : dict, JSON-ready
    problems : list of str
    filter_flags : pandas.DataFrame, columns ``FLAG_COLUMNS``: the paper's GESD filter
    filter_masks : dict reason -> (F, B, NB) bool, the paper's GESD filter
    inputs : list of Path, prediction and mo-cap files the run read
    """

    flags: pd.DataFrame
    masks: dict
    errors: np.ndarray | None
    summary: dict
    problems: list = field(default_factory=list)
    filter_flags: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=FLAG_COLUMNS))
    filter_masks: dict = field(default_factory=dict)
    inputs: list = field(default_factory=list)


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
    from concurrent.futures import ThreadPoolExecutor

    cfg = cfg or FlagConfig()
    t0 = time.perf_counter()
    sp = seq.species
    bodies = [b.prefix for b in sp.bodies]
    missing = body_missing(seq.points3d, sp)
    with ThreadPoolExecutor(1, thread_name_prefix="pop3d-qa-pose-flags") as side:
        poses = side.submit(_pose_flags, seq, mocap, missing, cfg)
        flags, filt, errors, reports, problems, inputs = _prediction_flags(seq, predictions, ~missing, cfg,
                                                                           side)
        more, more_problems, more_inputs = poses.result()
    flags.update(more)
    problems += more_problems
    inputs += more_inputs
    table = flag_rows(flags, seq.birds, bodies)
    filter_table = flag_rows(filt, seq.birds, bodies)
    masks = {r: m for r, (m, _) in flags.items()}
    filter_masks = {r: m for r, (m, _) in filt.items()}
    summary = _summary(seq, table, {**masks, **filter_masks}, cfg, problems, time.perf_counter() - t0,
                       missing)
    summary["gesd_filter"] = {"units": int(sum(m.sum() for m in filter_masks.values())),
                              "meaning": "the paper's GESD filter: the detector disagrees with the "
                                         "annotation in >= 2 cameras (either may be wrong)"}
    summary.update(reports)
    return QaResult(table, masks, errors, summary, problems, filter_table, filter_masks, inputs)


def _prediction_flags(seq, predictions, posed, cfg, side):
    """The flags from the detector's predictions (none without them): reviewer flags (reason ->
    (mask, score)), the paper's filter, the errors (C, F, B, K), the summaries of the
    detector-3D test and the rigidity report, problems and the files read.

    The paper's flags are combined and the rigidity report computed on the ``side`` executor
    while this thread runs the detector-3D test (numpy's passes release the GIL; those two
    set no warnings filter, a process-wide state that the test's threads set)."""
    from .rigidity import rigidity_report

    sp = seq.species
    problems, inputs, flags, filt = [], [], {}, {}
    if predictions is None:
        problems.append("no predictions: detector flags skipped")
        return flags, filt, None, {}, problems, inputs
    kp = sp.keypoint_point_index
    size = bird_size_px(seq.points3d, seq.cameras, kp)
    errors, unsure = detector_errors(predictions.points_px, predictions.likelihood,
                                     seq.points2d, size, cfg.likelihood_threshold, keypoint_index=kp)
    outl = gesd_outliers(errors, cfg.alpha, cfg.max_outlier_fraction, problems,
                         (seq.camera_names, sp.keypoint_names))
    paper = side.submit(detector_flags, errors, unsure, outl, sp.keypoint_body, len(sp.bodies), posed, cfg)
    rigidity = side.submit(rigidity_report, errors, sp.keypoint_names)
    det3 = annotation_test(predictions.points_px, predictions.likelihood, seq.cameras,
                           seq.points3d[:, :, kp], size, sp, posed, cfg)
    paper = paper.result()
    filt["detector"] = paper["detector"]
    flags["detector_3d"] = (det3.mask, det3.score)
    flags["low_likelihood"] = paper["low_likelihood"]
    problems += list(predictions.problems)
    inputs += [Path(p) for p in predictions.sources if p]
    reports = {"detector_3d": det3.summary(sp.keypoint_names),
               "rigidity": rigidity.result().summary(seq.birds)}
    return flags, filt, errors, reports, problems, inputs


def _pose_flags(seq, mocap, missing, cfg):
    """The flags that need no predictions: mo-cap (residual, marker distance; skipped without
    ``mocap``), motion and gaps; with their problems and the files read.

    :func:`run_qa` runs it on a thread beside :func:`_prediction_flags` (numpy's passes release
    the GIL): it sets no warnings filter (a process-wide state the other thread changes).
    """
    flags, problems, inputs = {}, [], []
    if mocap is not None:
        flags["residual"] = residual_flags(mocap.residual, cfg.residual_alpha,
                                           cfg.max_outlier_fraction, problems)
        flags["marker_distance"] = marker_distance_flags(mocap.deviation, cfg.marker_distance_mm)
        problems += list(mocap.problems)
        inputs += list(getattr(mocap, "inputs", []))
    else:
        problems.append("no raw mo-cap/templates (POP3DAP_Data/Data): residual and marker-distance "
                        "flags skipped")
    flags.update(motion_flags(seq.points3d, seq.species, cfg))
    flags["gap"] = gap_flags(missing)
    return flags, problems, inputs


def _summary(seq, table, masks, cfg, problems, seconds, missing) -> dict:
    by_reason = table.groupby("reason").size().to_dict() if len(table) else {}
    stats = gap_statistics(seq.points3d, seq.species, seq.birds, missing)
    filt = np.zeros(next(iter(masks.values())).shape, bool)
    for r in FILTER_REASONS:
        if r in masks:
            filt |= masks[r]
    return {"sequence": seq.name, "frames": int(seq.n_frames), "birds": list(seq.birds),
            "flags_meaning": "a flag in flags.csv says: the annotation is wrong here",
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
    return np.where(filtered_point_mask(masks, species)[None, ..., None], np.nan, points2d)


def filtered_point_mask(masks: dict, species) -> np.ndarray:
    """(F, B, P) bool: the points :func:`filtered_points2d` blanks (every point of a body part
    flagged for a reason in :data:`FILTER_REASONS`), to filter one camera at a time."""
    F, B, NB = next(iter(masks.values())).shape
    unit = np.zeros((F, B, NB), bool)
    for r in FILTER_REASONS:
        if r in masks:
            unit |= masks[r]
    return unit[:, :, np.asarray(species.point_body)]
