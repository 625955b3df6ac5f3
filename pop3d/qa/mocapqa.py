"""Mo-cap quality signals at video frames: rigid-fit residuals and inter-marker distances.

Both come from the raw marker trajectories (``POP3DAP_Data/Data/Raw3DTrackingData.csv``)
and the per-bird marker templates (``<bird>.mp``), which the published dataset
may lack; then only the detector and motion flags are available. ``pop3d run``'s fits
(``Data/<T>.poses.npz``) carry both signals for every mo-cap frame, and are used
instead when they were fitted from the current files (:func:`reusable_poses`).

Video frame f is matched to mo-cap frame ``round(sync(f))`` (the reference
pipeline's rule, which the published points follow) or, with ``rows="bracket"``,
to both mo-cap frames around ``sync(f)`` (worst of the two; what SLERP
interpolation uses).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pop3d.errors import Pop3dError
from pop3d.pipeline.kabsch import marker_distance_deviation

if TYPE_CHECKING:
    from pop3d.pipeline.poses import PoseFits

__all__ = ["MocapQuality", "marker_distance_deviation", "mocap_quality", "load_mocap_quality",
           "reusable_poses"]


@dataclass
class MocapQuality:
    """Per video frame, bird and body part.

    Attributes
    ----------
    residual : (F, B, NB) float64, RMS rigid-fit residual, mm, NaN = no fit
    deviation : (F, B, NB) float64, largest |inter-marker distance - template|, mm
    mocap_rows : (F,) float64, mo-cap frame used for each video frame (NaN = no sync)
    problems : list of str
    inputs : list of Path, the raw tracking and marker template files read
    """

    residual: np.ndarray
    deviation: np.ndarray
    mocap_rows: np.ndarray
    problems: list = field(default_factory=list)
    inputs: list = field(default_factory=list)


def _video_rows(mocap_frames, mocap_time, rows: str):
    """Row indices (F, 2) into the mo-cap arrays for every video frame (-1 = none)."""
    frames = np.asarray(mocap_frames, dtype=np.float64)
    r = np.interp(mocap_time, frames, np.arange(frames.size, dtype=np.float64))
    bad = ~np.isfinite(mocap_time) | (mocap_time < frames[0] - 0.5) | (mocap_time > frames[-1] + 0.5)
    if rows == "round":
        a = np.floor(r + 0.5)
        b = a
    elif rows == "bracket":
        a, b = np.floor(r), np.ceil(r)
    else:
        raise Pop3dError(f"mocap rows must be 'round' or 'bracket', not {rows!r}")
    out = np.stack([a, b], axis=-1)
    out[bad] = -1
    return np.nan_to_num(out, nan=-1).astype(np.int64)


def _at_video(values, idx):
    """(T, B, NB) -> (F, B, NB), worst of the rows in ``idx`` (F, 2)."""
    padded = np.concatenate([values, np.full((1,) + values.shape[1:], np.nan)], axis=0)
    take = np.where(idx < 0, values.shape[0], idx)
    return np.fmax(padded[take[:, 0]], padded[take[:, 1]])


def mocap_quality(mocap, templates: dict, species, birds, mocap_time, rows: str = "round",
                  poses=None, used_only: bool = False) -> MocapQuality:
    """Residuals and inter-marker distance changes at video frames.

    Parameters
    ----------
    mocap : pop3d.mocap.MocapData or None
        None only with ``poses`` that carry their marker distance deviations.
    templates : dict bird -> {marker: (3,) body mm}
    species : pop3d.species.Species
    birds : sequence of str (B)
    mocap_time : (F,) float64, fractional mo-cap frame of each video frame (NaN = no sync)
    rows : {"round", "bracket"}
    poses : pop3d.pipeline.poses.PoseSeries or PoseFits, optional
        The rigid fits of exactly this mo-cap data and these templates (``pop3d run``'s,
        see :func:`reusable_poses`); default: fitted here. Their ``deviation`` (kept by
        :func:`pop3d.pipeline.poses.fit_poses`) is used when present, else the distances are
        measured on ``mocap``.
    used_only : bool
        ``mocap`` holds only the rows the video frames use, in order, of the mo-cap frames
        ``poses.frames`` (:func:`_used_rows_only`); ``poses`` required.
    """
    from pop3d.pipeline.poses import fit_poses, marker_labels, template_markers

    if poses is None:
        poses = fit_poses(mocap, templates, species, birds=list(birds))
    T, B, NB = poses.residual.shape
    idx = _video_rows(poses.frames, np.asarray(mocap_time, dtype=np.float64), rows)  # = mocap.frames unless used_only
    dev = poses.deviation
    if dev is None:  # a poses file written without them: measured at the rows video frames use
        used = np.unique(idx[idx >= 0])
        dev = np.full((T, B, NB), np.nan)
        for b, bird in enumerate(birds):
            for k, body in enumerate(species.bodies):
                labels = [marker_labels(mocap.labels, bird, m) for m in body.markers]
                meas = mocap.select([lab or "" for lab in labels])
                dev[used, b, k] = marker_distance_deviation(
                    template_markers(templates[bird], bird, body.markers), meas if used_only else meas[used])
    return MocapQuality(_at_video(poses.residual, idx), _at_video(dev, idx),
                        np.where(idx[:, 0] >= 0, idx[:, 0], np.nan).astype(np.float64),
                        list(poses.problems))


def reusable_poses(ws, seq, raw, template_paths) -> PoseFits | None:
    """The fits of ``pop3d run``'s poses (``Data/<T>.poses.npz``) when they were fitted from the
    current files, else None.

    They are reused when the file is newer than the raw tracking and every marker
    template (so it was fitted after they last changed) and has the sequence's birds
    and bodies; :func:`load_mocap_quality` also checks that they cover the same
    mo-cap frames. The file is not listed among the QA inputs: it is a cache of a
    function of the raw tracking and the templates, which are listed.
    """
    p = ws.poses_path
    if not p.exists():
        return None
    newest_input = max(Path(f).stat().st_mtime_ns for f in [raw, *template_paths])
    if p.stat().st_mtime_ns < newest_input:
        return None
    poses = ws.read_pose_fits()
    bodies = [b.prefix for b in seq.species.bodies]
    if poses is None or list(poses.birds) != list(seq.birds) or list(poses.bodies) != bodies:
        return None
    return poses


def load_mocap_quality(seq, rows: str = "round", ws=None) -> MocapQuality | None:
    """Mo-cap quality of a sequence from its ``POP3DAP_Data/Data`` files, or None.

    Parameters
    ----------
    seq : pop3d.sequence.Sequence
        Its first camera's sync maps video frames to mo-cap frames.

    ws : pop3d.workspace.Workspace, optional
        Reuse its poses file when it was fitted from the current files (:func:`reusable_poses`)
        instead of fitting every body in every mo-cap frame again.

    Returns
    -------
    MocapQuality, or None when the raw tracking, a marker template or the sync is
    missing (the published dataset ships none of them); the QA report then says
    that the residual and marker-distance flags were skipped.
    """
    from pop3d.io import pipeline_files as pf

    raw = pf.raw_tracking_path(seq.path)
    if not Path(raw).exists():
        return None
    sync = next((s for s in (seq.sync or []) if s is not None), None)
    if sync is None:
        return None
    templates = {}
    for bird in seq.birds:
        p = pf.marker_template_path(seq.path, bird)
        if not Path(p).exists():
            return None
        templates[bird] = pf.read_marker_template(p)
    time = sync.video_to_mocap(np.arange(seq.n_frames))
    paths = [pf.marker_template_path(seq.path, b) for b in seq.birds]
    poses = reusable_poses(ws, seq, raw, paths) if ws is not None else None
    mocap, used_only = None, False
    if poses is None or poses.deviation is None:  # else run's fits carry everything: no markers read
        mocap = None if poses is None else _used_rows_only(raw, poses.frames, time, rows)
        used_only = mocap is not None
        if mocap is None:
            mocap = pf.read_raw_tracking(raw)
            if poses is not None and not np.array_equal(poses.frames, mocap.frames.astype(np.float64)):
                poses = None
    out = mocap_quality(mocap, templates, seq.species, seq.birds, time, rows, poses=poses, used_only=used_only)
    out.inputs = [Path(raw)] + [Path(p) for p in paths]
    return out


def _used_rows_only(raw, frames, mocap_time, rows: str):
    """The raw tracking's rows that video frames use (only those parsed, in order), or None.

    ``frames``: the mo-cap frame numbers of the reusable poses (fitted from this file).
    Only those rows' markers enter :func:`mocap_quality` once the poses are reused, so
    about a third of the file is parsed. None (read it all) when the rows read do not
    have the poses' frame numbers (the file is not the one they were fitted from).
    """
    from pop3d.io import pipeline_files as pf

    frames = np.asarray(frames, dtype=np.float64)
    if frames.size == 0:
        return None
    idx = _video_rows(frames, mocap_time, rows)
    used = np.unique(idx[idx >= 0])
    part = pf.read_raw_tracking(raw, rows=used)
    if not np.array_equal(part.frames.astype(np.float64), frames[used]):
        return None
    return part
