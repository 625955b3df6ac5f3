"""``pop3d assemble``: build a sequence in the published layout from a recording's raw materials.

Steps (each reports its figures and refuses, with the reason, a result that
is not good enough: :class:`~pop3d.errors.EmptyResultError`, exit 4):

1. intrinsics per camera from its ChArUco board views;
2. mo-cap import: markers assigned to birds, templates, gaps, the sync object;
3. sync per camera from the LED flashes (the LED found in the image with
   ``led_box="auto"``), drift held within what clocks can do;
4. extrinsics per camera from the clicks on mo-cap markers (3D through the
   sync), then a check that the clicked markers reproject best at the sync's
   time offset (the lag that minimises their reprojection error must agree
   with the flashes);
5. every file written together (:func:`pop3d.atomic.commit_set`): the metadata
   row, ``CalibrationInfo/`` pickles and SyncArrays, ``Videos/``,
   ``POP3DAP_Data/Data/Raw3DTrackingData.csv`` (sync object included),
   ``<bird>.mp`` templates, ``species.toml`` and the sidecar.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import EmptyResultError, Pop3dError
from .inputs import RawTrial, find_raw_trial, read_clicks
from .steps import Limits, StepReport, extrinsics_step, intrinsics_step, mocap_step, sync_step

__all__ = ["assemble", "AssembleResult", "Limits", "StepReport", "find_raw_trial"]


@dataclass
class AssembleResult:
    """What :func:`assemble` built: the sequence folder, cameras, syncs and the per-step reports."""

    seq_dir: Path
    cameras: list
    syncs: list
    reports: list = field(default_factory=list)
    written: list = field(default_factory=list)

    def summary(self) -> dict:
        """JSON-ready."""
        return {"sequence": str(self.seq_dir), "cameras": [c.name for c in self.cameras],
                "steps": [r.as_dict() for r in self.reports], "written": [str(p) for p in self.written]}


def _trial(raw: RawTrial, trial: str | None, n_birds: int) -> str:
    from ..io.layout import TRIAL_RE

    name = trial or raw.root.name
    m = TRIAL_RE.match(name)
    if not m:
        raise Pop3dError(f"{raw.root}: the trial name {name!r} is not SequenceS_nNN_DDMMYYYY; pass --trial")
    if int(m["n"]) != n_birds:
        raise Pop3dError(f"trial {name!r} says {int(m['n'])} birds but the mo-cap has {n_birds}")
    return name


def click_lag_ms(cam, mi, clicks, sync_res, lags_ms=np.arange(-50.0, 50.5, 1.0)):
    """Lag (ms, + = mo-cap later) at which the clicked markers reproject best, and that error (px)."""
    from .steps import click_points

    rate = mi.mocap.rate
    errs = []
    for lag in lags_ms:
        def v2m(f, lag=lag):
            return sync_res.a + sync_res.b * np.asarray(f, float) + lag * rate / 1e3
        _, px, X, _ = click_points(mi, clicks, v2m)
        e = np.linalg.norm(cam.project(X) - px, axis=1)
        errs.append(np.nanmedian(e) if np.isfinite(e).any() else np.inf)
    errs = np.array(errs)
    k = int(np.argmin(errs))
    return float(lags_ms[k]), float(errs[k])


def assemble(raw_dir, out_root, species=None, spec=None, clicks=None, led_box="auto", trial=None,
             sync_object=None, limits: Limits | None = None, progress=None) -> AssembleResult:
    """Build the sequence of ``raw_dir`` under the dataset root ``out_root``.

    Parameters
    ----------
    raw_dir : path, see :mod:`pop3d.assemble.inputs`.
    species : Species, optional (pigeon).
    spec : pop3d.calib.charuco.BoardSpec, optional (8x11, 24 mm, 18.75 mm, DICT_4X4_1000).
    clicks : path, optional (default ``raw_dir/marker_clicks.csv``).
    led_box : ``"auto"`` or (x, y, w, h) px, the same box for every camera.
    progress : callable(str), optional, told each step as it starts.

    Raises
    ------
    EmptyResultError
        A step's result is not good enough (nothing is written).
    """
    from ..calib.charuco import BoardSpec
    from ..species import default_species

    say = progress or (lambda text: None)
    limits = limits or Limits()
    species = species or default_species()
    spec = spec or BoardSpec()
    raw = find_raw_trial(raw_dir, clicks)
    if raw.clicks is None:
        raise Pop3dError(f"{raw.root}: no marker_clicks.csv (camera,frame,subject,marker,x,y); pass --clicks")
    per_cam_clicks = read_clicks(raw.clicks)
    reports: list[StepReport] = []
    cams = []
    for name in raw.cameras:
        say(f"intrinsics {name}")
        cam, rep = intrinsics_step(raw.boards[name], name, spec, limits)
        cams.append(cam)
        reports.append(rep)
    say("mo-cap")
    mi, rep = mocap_step(raw.mocap, species, limits, sync_object)
    reports.append(rep)
    name = _trial(raw, trial, len(mi.assignment.birds))
    syncs, signals, posed = [], [], []
    for cam in cams:
        say(f"sync {cam.name}")
        res, signal, srep = sync_step(raw.videos[cam.name], cam.name, mi, led_box, limits)
        reports.append(srep)
        clicks_c = per_cam_clicks.get(cam.name, [])
        say(f"extrinsics {cam.name}")
        posed_cam, _, erep = extrinsics_step(cam, mi, clicks_c, res.sync.video_to_mocap, limits)
        lag, err = click_lag_ms(posed_cam, mi, clicks_c, res)
        srep.figures.update(click_lag_ms=lag, click_error_at_lag_px=err)
        if abs(lag) > limits.lag_agree_ms:
            raise EmptyResultError(f"sync {cam.name}: the clicked markers reproject best {lag:+.0f} ms away from "
                                   f"the flash sync (limit {limits.lag_agree_ms:.0f} ms): wrong LED box or shift?")
        reports.append(erep)
        syncs.append(res)
        signals.append(signal)
        posed.append(posed_cam)
    from .writeout import write_assembled

    say("writing")
    seq_dir, written = write_assembled(out_root, name, raw, species, mi, posed, syncs, signals, reports)
    return AssembleResult(seq_dir, posed, syncs, reports, written)


def parse_led_box(text: str):
    """``auto`` or ``x,y,w,h`` (px) -> ``"auto"`` or a 4-tuple of int."""
    if text.strip().lower() == "auto":
        return "auto"
    parts = re.split(r"\s*,\s*", text.strip())
    try:
        box = tuple(int(v) for v in parts)
    except ValueError:
        box = ()
    if len(box) != 4 or box[2] <= 0 or box[3] <= 0 or min(box[:2]) < 0:
        raise Pop3dError(f"--led-box must be auto or x,y,w,h in px (w, h > 0), got {text!r}")
    return box
