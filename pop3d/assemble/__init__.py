"""``pop3d assemble``: build a sequence in the published layout from a recording's raw materials.

Steps (each reports its figures and refuses, with the reason, a result that
is not good enough: :class:`~pop3d.errors.EmptyResultError`, exit 4):

1. intrinsics per camera from its ChArUco board views;
2. mo-cap import: markers assigned to birds, templates, gaps, the sync object;
3. sync per camera from the LED flashes (the LED found in the image with
   ``led_box="auto"``), drift the most likely one the LED edges allow given what clocks do, with its 1-sigma;
4. extrinsics per camera from the clicks on mo-cap markers (3D through the
   sync), then a check that the clicked markers reproject best at the sync's
   time offset (the lag that minimises their reprojection error must agree
   with the flashes), and the offset moved to that lag within the window the
   flashes allow (each matched flash inside its video and mo-cap frame), the
   pose solved again;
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
from .joint import CLICKS_CHI2_LIMIT, clicks_misfit, flash_window, markers_disagree, move_sync
from .steps import Limits, StepReport, extrinsics_step, intrinsics_step, mocap_step, sync_step

__all__ = ["assemble", "AssembleResult", "Limits", "StepReport", "find_raw_trial", "RawTrial", "parse_led_box"]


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


#: lags tried by :func:`click_lag_ms`, ms (every 2 ms over +-100 ms)
CLICK_LAGS_MS = np.arange(-100.0, 100.5, 2.0)


def click_lag_ms(cam, mi, clicks, sync_res, lags_ms=CLICK_LAGS_MS):
    """Lag (ms, + = mo-cap later) at which the clicked markers reproject best.

    Returns (lag ms, median error at that lag px, median error at lag 0 px).
    """
    from .steps import click_points

    rate = mi.mocap.rate
    errs = []
    for lag in lags_ms:
        def v2m(f, lag=lag):
            return sync_res.a + sync_res.b * np.asarray(f, float) + lag * rate / 1e3
        _, px, X, _ = click_points(mi, clicks, v2m)
        e = np.linalg.norm(cam.project(X) - px, axis=1)
        e = e[np.isfinite(e)]
        errs.append((np.mean(np.minimum(e, 5.0) ** 2), np.median(e)) if e.size else (np.inf, np.inf))
    cost, med = np.array(errs).T  # mean squared error, capped at 5 px (a swapped marker counts little)
    k = int(np.argmin(cost))
    return float(lags_ms[k]), float(med[k]), float(med[int(np.argmin(np.abs(lags_ms)))])


def refine_offset_with_clicks(cam, posed, mi, clicks, res, srep, limits: Limits):
    """Move the time offset to where the clicked markers reproject best, inside the window the
    flashes allow (:func:`flash_window`), re-solving the pose once; returns the posed camera."""
    lo, hi = flash_window(res)
    rate, a0 = mi.mocap.rate, res.a
    if lo > hi:  # the flashes disagree with each other by more than their frames: keep their fit
        srep.warnings.append("the flashes' frame windows do not overlap: the offset is not refined by the clicks")
        return posed, None
    for lags in (np.arange(-20.0, 20.25, 0.5), np.arange(-4.0, 4.05, 0.1)):
        lag, _, _ = click_lag_ms(posed, mi, clicks, res, lags)
        move_sync(res, np.clip(res.a + lag * rate / 1e3, lo, hi))
        posed, _, erep = extrinsics_step(cam, mi, clicks, res.sync.video_to_mocap, limits)
    srep.figures.update(offset_moved_ms=(res.a - a0) / rate * 1e3,
                        flash_window_ms=[(lo - a0) / rate * 1e3, (hi - a0) / rate * 1e3],
                        offset_s=float(res.offset_s))
    return posed, erep


def assemble(raw_dir, out_root, species=None, spec=None, clicks=None, led_box="auto", trial=None,
             sync_object=None, limits: Limits | None = None, progress=None, blobs: bool = False,
             mapping=None) -> AssembleResult:
    """Build the sequence of ``raw_dir`` under the dataset root ``out_root``.

    Parameters
    ----------
    raw_dir : path (see :mod:`pop3d.assemble.inputs`) or a RawTrial (videos, board views, mo-cap
        and clicks chosen one by one, as the recording wizard does).
    species : Species, optional (pigeon).
    spec : pop3d.calib.charuco.BoardSpec, optional (8x11, 24 mm, 18.75 mm, DICT_4X4_1000).
    clicks : path, optional (default ``raw_dir/marker_clicks.csv``).
    led_box : ``"auto"`` or (x, y, w, h) px, the same box for every camera, or a dict
        camera -> box or ``"auto"`` (cameras not in it: ``"auto"``).
    mapping : path, optional, mo-cap labels -> bodies and markers (:func:`pop3d.mocap.assign.read_mapping`).
    progress : callable(str), optional, told each step as it starts.
    blobs : bool
        Also refine each camera's pose and time offset on every mo-cap marker found
        in its video (:mod:`pop3d.assemble.blobs`: about a thousand per camera in 10 s
        of 2 birds; off by default: it reads every video twice, and at 1280x720, where
        a marker is 1-3 px across, their centres are biased by up to 1 px).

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
    raw = raw_dir if isinstance(raw_dir, RawTrial) else find_raw_trial(raw_dir, clicks)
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
    from ..mocap.assign import read_mapping

    mi, rep = mocap_step(raw.mocap, species, limits, sync_object,
                         mapping=read_mapping(mapping, species) if mapping else None)
    reports.append(rep)
    name = _trial(raw, trial, len(mi.assignment.birds))
    syncs, signals, posed, sreps, ereps = [], [], [], [], []
    for cam in cams:
        say(f"sync {cam.name}")
        box = led_box.get(cam.name, "auto") if isinstance(led_box, dict) else led_box
        res, signal, srep = sync_step(raw.videos[cam.name], cam.name, mi, box, limits)
        reports.append(srep)
        clicks_c = per_cam_clicks.get(cam.name, [])
        say(f"extrinsics {cam.name}")
        posed_cam, _, erep = extrinsics_step(cam, mi, clicks_c, res.sync.video_to_mocap, limits)
        lag, err, err0 = click_lag_ms(posed_cam, mi, clicks_c, res)
        srep.figures.update(click_lag_ms=lag, click_error_at_lag_px=err, click_error_px=err0)
        # the clicks are too few and noisy to time the sync to a few ms, but a wrong LED, shift or file
        # makes them fit clearly better elsewhere
        if abs(lag) > limits.lag_agree_ms and err0 > 1.5 * err + 0.5:
            raise EmptyResultError(f"sync {cam.name}: the clicked markers reproject clearly better {lag:+.0f} ms away "
                                   f"from the flash sync ({err:.1f} px there, {err0:.1f} px at the flash sync): "
                                   "wrong LED box, whole-period shift or mo-cap file?")
        moved, new_rep = refine_offset_with_clicks(cam, posed_cam, mi, clicks_c, res, srep, limits)
        if new_rep is not None:
            posed_cam, erep = moved, new_rep
        reports.append(erep)
        syncs.append(res)
        signals.append(signal)
        posed.append(posed_cam)
        sreps.append(srep)
        ereps.append(erep)
    if blobs:
        posed = _refine_on_markers(raw, cams, posed, mi, syncs, per_cam_clicks, limits, sreps, ereps, say)
    for srep, res in zip(sreps, syncs):
        srep.figures.update(map_a=float(res.a), map_b=float(res.b))  # mo-cap frame = a + b * video frame
    from .writeout import write_assembled

    say("writing")
    seq_dir, written = write_assembled(out_root, name, raw, species, mi, posed, syncs, signals, reports)
    return AssembleResult(seq_dir, posed, syncs, reports, written)


def _refine_on_markers(raw, cams, posed, mi, syncs, per_cam_clicks, limits, sreps, ereps, say):
    """Markers found in every video, then every pose and time offset refined together on them."""
    from .blobs import find_marker_blobs
    from .joint import observations_of, refine_all_cameras

    from ..calib.extrinsics import image_coverage

    cols = np.asarray(mi.assignment.index)  # (B, M): the markers of each bird
    obs = []
    for cam, res, erep in zip(posed, syncs, ereps):
        say(f"markers in the video {cam.name}")
        found = find_marker_blobs(raw.videos[cam.name], cam, mi.mocap, cols, res.sync.video_to_mocap)
        erep.figures.update(n_blobs=int(found.frames.size), blob_coverage=image_coverage(found.px, cam.size),
                            n_blob_candidates=found.stats.get("n_candidates", 0),
                            blob_rms_px=found.stats.get("rms_px", float("nan")),
                            first_pose_offset_px=found.stats.get("first_pose_offset_px"))
        obs.append(observations_of(mi, per_cam_clicks.get(cam.name, []), found, res))
    say("all cameras together")
    before = [(r.a, r.b, _click_errors_px(c, mi, per_cam_clicks.get(c.name, []), r)) for c, r in zip(posed, syncs)]
    kept = [(dict(s.figures), list(s.warnings), dict(e.figures)) for s, e in zip(sreps, ereps)]  # the clicks' own
    obs, points = _shift_found_markers(posed, mi, syncs, obs, [len(per_cam_clicks.get(c.name, [])) for c in posed],
                                       limits, ereps)
    out = refine_all_cameras(posed, mi, syncs, obs, limits, sreps, ereps, points)
    for e in ereps:  # the markers found were moved by the shift: its uncertainty moves every camera alike
        shift_sd = e.figures.get("marker_centre_shift_sd_mm")
        if shift_sd is not None and "centre_sd_mm" in e.figures:
            e.figures["centre_sd_mm"] = float(np.hypot(e.figures["centre_sd_mm"], np.linalg.norm(shift_sd)))
    for k, (cam, res, (a, b, own)) in enumerate(zip(out, syncs, before)):
        misfit, n = clicks_misfit(own, _click_errors_px(cam, mi, per_cam_clicks.get(cam.name, []), res))
        if markers_disagree(misfit, n):  # the markers found pull the pose away from what the clicks show
            res.b = b
            move_sync(res, a)
            out[k] = posed[k]
            sreps[k].figures, sreps[k].warnings, ereps[k].figures = kept[k]  # what the flashes and clicks said
            ereps[k].warnings.append(
                f"the markers found in the video fit the clicks worse than the clicks' own pose by a chi-square of "
                f"{misfit:.0f} over {n} clicks (the 0.1% level of the pose's 6 parameters is {CLICKS_CHI2_LIMIT:g}, "
                f"and {misfit / n:.1f} per click is more than their own scatter; wrong blobs, such as markers too "
                "small to see, taken for them?): pose and sync from the clicks kept")
            ereps[k].figures["markers_rejected"] = True
        ereps[k].figures.update(clicks_misfit_chi2=round(misfit, 2), clicks_compared=n)
    for cam, erep in zip(out, ereps):
        erep.warnings = [w for w in erep.warnings if "clicks cover" not in w]
        cov = erep.figures["image_coverage"]
        if cov < limits.click_coverage_warn:
            erep.warnings.append(f"the markers seen by {cam.name} cover {100 * cov:.1f}% of the image: the pose "
                                 "is less certain far from where the birds walked")
    return out


def _shift_found_markers(cams, mi, syncs, obs, n_clicks, limits, ereps):
    """(observations, points): the markers found pointed at the mo-cap markers moved by the world shift the
    clicks show (:func:`pop3d.assemble.centreshift.marker_centre_shift`: a ball's lit top), said in every
    extrinsics report (``marker_centre_shift_mm``, its 1-sigma, the clicks it rests on); unchanged when
    the clicks cannot tell (fewer than 12 fit)."""
    from .centreshift import marker_centre_shift, shifted_observations, with_shifted_copy
    from .joint import lag_bounds_ms

    pts, rate = mi.mocap.points, mi.mocap.rate
    bounds = lag_bounds_ms(syncs, rate, limits.lag_agree_ms)
    cs = marker_centre_shift(cams, obs, n_clicks, pts, mi.mocap.first_frame, rate, bounds)
    if cs is None:
        for e in ereps:
            e.warnings.append("too few clicks fit to tell where the markers found sit on the balls: their centres "
                              "are taken as the mo-cap's (a ball lit from above is found towards its top)")
        return obs, None
    for e in ereps:
        e.figures.update(marker_centre_shift_mm=[round(float(v), 3) for v in cs.shift_mm],
                         marker_centre_shift_sd_mm=[round(float(v), 3) for v in cs.sd_mm],
                         marker_centre_shift_clicks=cs.n_clicks)
    M = pts.shape[1]
    return [shifted_observations(o, n, M) for o, n in zip(obs, n_clicks)], with_shifted_copy(pts, cs.shift_mm)


def _click_errors_px(cam, mi, clicks, res) -> np.ndarray:
    """(N,) px: the reprojection error of each of ``clicks`` under ``cam`` and the sync ``res`` (NaN where its
    marker is not tracked)."""
    from .steps import click_points

    _, px, X, _ = click_points(mi, clicks, res.sync.video_to_mocap)
    return np.linalg.norm(cam.project(X) - px, axis=1) if len(px) else np.empty(0)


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
