"""``pop3d sync VIDEO MOCAP --box x,y,w,h``: video <-> mo-cap sync from LED flashes."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from pop3d.errors import FormatError, Pop3dError

from ..calib import ledsync
from ..calib.formats import read_calibration
from ..mocap.importers import read_mocap
from ..calib.plots import plot_sync
from ..progress import progress_bar as tqdm  # only on a terminal
from ..sync_markers import sync_columns  # noqa: F401  (moved to the backend; re-exported)
from . import print_json
from .cmd_calibrate import _pick_camera

__all__ = ["register"]


def register(subparsers) -> None:
    """Add the ``sync`` sub-command."""
    p = subparsers.add_parser(
        "sync", help="synchronise a video with the mo-cap from LED flashes; write the SyncArray",
        description="Find LED flashes in VIDEO (rise of the max pixel value inside --box by more than "
                    "--threshold) and in MOCAP (the sync object's marker count: --on lit, --off dark), match "
                    "the trains (missed flashes filled from the period, spurious ones dropped), fit offset and "
                    "drift and write the dataset's SyncArray pickle. Flash trains alone cannot tell a whole-"
                    "period shift (e.g. a missed first flash); give --check-camera and --check-points to decide "
                    "by projecting markers into the video, or --shift to force it.")
    p.add_argument("video", type=Path)
    p.add_argument("mocap", type=Path, help="Vicon CSV, C3D or Raw3DTrackingData.csv")
    p.add_argument("--box", required=True,
                   help="x,y,w,h of the LED in the video, px, or auto (found from flashes on the mo-cap's period)")
    p.add_argument("--sync-object", required=True, help="subject name of the sync object in the mo-cap")
    p.add_argument("--threshold", type=float, default=30.0, help="brightness rise of a flash (default 30)")
    p.add_argument("--on", type=int, default=6, help="sync markers seen when lit (default 6)")
    p.add_argument("--off", type=int, default=4, help="sync markers seen when dark (default 4)")
    p.add_argument("--fps", type=float, help="video frame rate (default: from the file)")
    p.add_argument("--shift", type=int, help="force the whole-period shift (see --json 'candidates')")
    p.add_argument("--max-drift-ppm", type=float, default=200.0,
                   help="largest clock drift accepted (default 200 ppm); when the flashes span too short a time "
                        "to measure the drift to this, the nominal rates are used")
    p.add_argument("--check-camera", type=Path, help="calibration of this camera (any format)")
    p.add_argument("--camera", help="camera name inside --check-camera (default: the first)")
    p.add_argument("--check-points", type=Path, help="CSV frame,label,u_px,v_px of markers seen in the video")
    p.add_argument("--reach", type=int, default=3,
                   help="pairs stay on a lit frame up to this many frames past a flash onset when one rounds to "
                        "a whole mo-cap frame within 0.6 ms, else move to the nearest frame that does (default 3)")
    p.add_argument("--out", type=Path, required=True, help="SyncArray pickle to write (e.g. T-Cam1-SyncArray.p)")
    p.add_argument("--plot", type=Path, help="PNG of both flash signals and the residuals")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=run)


def _box(text):
    try:
        box = [int(v) for v in text.split(",")]
    except ValueError:
        box = []
    if len(box) != 4:
        raise Pop3dError(f"--box must be x,y,w,h in px, got {text!r}")
    return box




def _read_check_points(path, labels):
    try:
        rows = list(csv.DictReader(Path(path).open(newline="")))
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    try:
        frames = sorted({int(r["frame"]) for r in rows})
        names = list(dict.fromkeys(r["label"] for r in rows))
        obs = np.full((len(frames), len(names), 2), np.nan)
        for r in rows:
            obs[frames.index(int(r["frame"])), names.index(r["label"])] = (float(r["u_px"]), float(r["v_px"]))
    except (KeyError, ValueError, TypeError) as exc:
        raise FormatError(path, f"expected columns frame,label,u_px,v_px ({exc})") from None
    missing = [n for n in names if n not in labels]
    if missing:
        raise FormatError(path, f"labels not in the mo-cap: {', '.join(missing)}")
    return np.array(frames), names, obs


def run(args) -> int:
    """Detect, match, fit and write; exit code 0."""
    box = "auto" if args.box.strip().lower() == "auto" else _box(args.box)
    mocap = read_mocap(args.mocap)
    fps = args.fps or ledsync.video_fps(args.video)
    count = ledsync.mocap_marker_count(mocap.points[:, sync_columns(mocap.labels, args.sync_object)])
    m_on = ledsync.detect_mocap_flashes(count, mocap.frames, args.on, args.off)
    m_lead = mocap.frames[0] - 0.5 if ledsync.leading_flash(count, (args.on - args.off) / 2) else None
    with tqdm(desc="reading video", unit="frame", file=sys.stderr, disable=None) as bar:
        if box == "auto":
            _, pm, _ = ledsync.grid_index(m_on if m_lead is None else np.concatenate([[m_lead], m_on]))
            lit = count > (args.on + args.off) / 2
            d = np.diff(np.concatenate([[0], lit.astype(np.int8), [0]]))
            runs = np.flatnonzero(d == -1) - np.flatnonzero(d == 1)
            found = ledsync.find_led_box(args.video, args.threshold, pm / mocap.rate * fps,
                                         float(np.median(runs)) / mocap.rate * fps, progress=bar)
            box, signal = found.box, found.signal
        else:
            signal = ledsync.video_flash_signal(args.video, box, bar)
    v_on = ledsync.detect_video_flashes(signal, args.threshold)
    scorer = check = None
    if args.check_camera and args.check_points:
        cam = _pick_camera(read_calibration(args.check_camera), args.camera, args.check_camera)
        frames, names, obs = _read_check_points(args.check_points, mocap.labels)
        scorer = ledsync.reprojection_scorer(cam, mocap.select(names), mocap.frames, frames, obs)
    elif args.check_camera or args.check_points:
        raise Pop3dError("--check-camera and --check-points go together")
    v_lead = -0.5 if ledsync.leading_flash(signal, args.threshold) else None
    res = ledsync.synchronise(v_on, m_on, fps, mocap.rate, scorer=scorer, shift=args.shift,
                              video_leading=v_lead, mocap_leading=m_lead, max_drift_ppm=args.max_drift_ppm,
                              period_from_mocap=True)
    for name, lead in (("video", v_lead), ("mo-cap", m_lead)):
        if lead is not None:
            res.warnings.append(f"the {name} starts during a flash: it is matched but not used in the fit")
    if scorer is not None:
        lag, _ = ledsync.best_lag(scorer, res.sync.video_to_mocap, np.arange(-200, 201, 10.0), mocap.rate)
        check = {"best_lag_ms": lag, "median_px": scorer(res.sync.video_to_mocap)}
    if args.reach < 0:
        raise Pop3dError("--reach must be >= 0")
    err_ms = ledsync.write_sync_array(args.out, res, args.reach, signal.size, span=True)
    if args.plot:
        plot_sync(res, signal, v_on, count, mocap.frames, m_on, args.plot, args.threshold)
    summary = {**res.summary(), "n_video_flashes": int(v_on.size), "n_mocap_flashes": int(m_on.size),
               "video_starts_lit": v_lead is not None, "mocap_starts_lit": m_lead is not None,
               "rounding_ms": err_ms, "check": check, "box": list(box), "written": str(args.out)}
    if args.json:
        print_json(summary)
    else:
        print(f"{v_on.size} video / {m_on.size} mo-cap flashes, {len(res.pairs)} matched (shift {res.shift}); "
              f"offset {res.offset_s:.4f} s, drift {res.drift_ppm:.1f} ppm, "
              f"RMS {summary['rms_ms']:.2f} ms")
        for w in res.warnings:
            print("warning: " + w, file=sys.stderr)
        if check:
            print(f"markers align best at a lag of {check['best_lag_ms']:.0f} ms "
                  f"(median {check['median_px']:.1f} px at 0)")
        print(f"wrote {args.out}")
    return 0
