"""How close is the LED sync of ``pop3d assemble`` to the true clocks, flash by flash?

    PYTHONPATH=. .venv/bin/python benchmarks/bench_sync.py --seeds 1000-1019 --seconds 60
    PYTHONPATH=. .venv/bin/python benchmarks/bench_sync.py --seeds 500-502 --seconds 10 --video \
        --resolution 640x360 [--work DIR]

Runs only the sync step of ``pop3d assemble`` (:func:`pop3d.assemble.steps.sync_on_signal`, the
LED edges matched and fitted) for N seeds and prints, per seed and camera, the error of the fitted
map at every flash against the synthetic truth (ms), the map's drift error (marked ? when not
identified), the edge fit's drift estimate with its 1-sigma and the half-width of every line the edges allow,
then a summary over the seeds: the largest flash error, the share within 2 ms, the empirical sd
of the drift estimate against the mean sd it reports, the share of drifts within 20 ppm, and how often
the true offset leaves the window of offsets the edges allow (the window's width is printed per camera).
Issue 21's goals: every flash within 2 ms, the drift within 20 ppm.

Two sources of the LED signal:

* default: the session's clocks exactly as ``pop3d synth --seed N --seconds S`` draws them
  (:func:`pop3d.synth.timing.make_clocks`), the LED brightness the renderer gives each frame
  (dark level + lit share of the exposure x (255 - dark), the LED box's max pixel), 1.5 grey
  levels of noise, whole grey levels; the mo-cap sync object exactly as the simulator writes it.
  Fast: long recordings and many seeds. No birds in the LED box, no video coding.
* ``--video``: ``pop3d synth --raw`` sessions (2 birds, rendered and encoded videos, the Nexus CSV),
  the mo-cap imported and the LED found in every video (``--led-box auto``), as ``pop3d assemble``
  does.

``--bird-over-led`` puts, in every camera's signal model, a bird over the LED for 4 frames at one
switch-on (drawn per camera; lit shares 0.25, 0.58, 0.55, 0.5 as read on the rendered 60 s session
seed 8801, Cam2); refused cameras are counted, a wrong whole-period shift shows as seconds off.

``--flash-period`` sets the LED period (the simulator's is 5 s), to separate the recording's
length from its number of flashes. ``--exposure`` sets the simulated shutter (share of the frame period), ``--assume-exposure`` what
the sync assumes; ``--led-ppm`` forces the LED box's clock error (0: an LED locked to the mo-cap,
every flash at the same phase of the 100 Hz samples).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).parents[1]
sys.path.insert(0, str(ROOT))

from pop3d.errors import EmptyResultError  # noqa: E402
from pop3d.assemble.steps import Limits, MocapImport, mocap_step, sync_on_signal, sync_step  # noqa: E402
from pop3d.mocap import MocapData  # noqa: E402
from pop3d.synth.timing import Clocks, make_clocks  # noqa: E402

N_STREAMS = 7  # pop3d.synth._STREAMS: the clocks are the first stream


def session_clocks(seed: int, seconds: float, exposure: float, led_ppm: float | None,
                   flash_period: float = 5.0) -> Clocks:
    """The clocks ``pop3d synth --seed SEED --seconds SECONDS`` draws (exposure, LED clock, period overridden)."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(N_STREAMS)[0])
    return make_clocks(seconds, rng, flash_period=flash_period, exposure_share=exposure, led_ppm=led_ppm)


def mocap_import(clocks: Clocks) -> MocapImport:
    """The sync box as the simulator writes it (4 passive markers, 2 LED markers seen while lit)."""
    T = clocks.n_mocap
    pts = np.zeros((T, 6, 3)) + np.arange(6)[None, :, None] * 10.0
    pts[~clocks.led_on(clocks.mocap_times()), 4:] = np.nan
    labels = [f"SyncBox:m{i}" for i in range(1, 5)] + ["SyncBox:led1", "SyncBox:led2"]
    data = MocapData(labels, pts, clocks.mocap_frames(), clocks.mocap_rate)
    return MocapImport(data, None, {}, list(range(6)), "SyncBox")


def led_signal(clocks: Clocks, rng) -> np.ndarray:
    """(F,) max pixel value in the LED box: dark 110-130, lit 255, mixed by the lit share of the exposure."""
    dark = rng.uniform(110, 130)
    s = dark + (255.0 - dark) * clocks.led_fraction() + rng.normal(0, 1.5, clocks.n_video)
    return np.clip(np.rint(s), 0, 255)


def bird_over_switch_on(s, clocks: Clocks, rng) -> np.ndarray:
    """``s`` with a bird over the LED from one frame before a drawn flash's switch-on for 4 frames."""
    on = (np.asarray(clocks.flash_times) - clocks.video_t0) * clocks.video_rate
    on = on[(on > 2) & (on < clocks.n_video - 4)]
    k = int(np.ceil(on[rng.integers(on.size)] + 0.5))
    dark = float(np.percentile(s, 10))
    s = s.copy()
    s[k - 1:k + 3] = np.rint(dark + (255.0 - dark) * np.array([0.25, 0.58, 0.55, 0.5]))
    return s


def errors(res, clocks: Clocks) -> dict:
    """Errors of a SyncResult against the true clocks: per flash (ms), drift (ppm)."""
    v = res.sync.video_frames.astype(np.float64)
    true_m = clocks.mocap_first_frame + (clocks.video_t0 + v / clocks.video_rate) * clocks.mocap_rate
    fit = res.a + res.b * v
    b_true = clocks.mocap_rate / clocks.video_rate
    drift_true = (b_true * clocks.video_fps / clocks.mocap_rate - 1) * 1e6
    identified = bool(_identified(res))
    ef = res.edge_fit
    win = res.edge_window()
    a_true = true_m - res.b * v  # the offset that would make the map exact at each flash
    inside = None if win is None else bool(np.all((a_true >= win[0] - 0.02) & (a_true <= win[1] + 0.02)))
    return {
        "flash_ms": ((fit - true_m) / clocks.mocap_rate * 1e3).round(3).tolist(),
        "drift_true_ppm": drift_true, "drift_identified": identified,
        "drift_err_ppm": float(res.drift_ppm - drift_true),  # the map's drift, identified or not
        "drift_sd_ppm": getattr(res, "drift_sd_ppm", None),
        "edge_drift_err_ppm": None if ef is None else float(ef.drift_ppm - drift_true),
        "edge_drift_sd_ppm": None if ef is None else float(ef.drift_sd_ppm),
        "edge_drift_halfwidth_ppm": None if ef is None else float(ef.drift_halfwidth_ppm),
        "n_edges": int(len(res.edge_boxes)), "led_ppm": clocks.led_ppm,
        "window_ms": None if win is None else float((win[1] - win[0]) / clocks.mocap_rate * 1e3),
        "truth_in_window": inside,
    }


def _identified(res) -> bool:
    """The sync says it measured the drift (``drift_identified``; in the code before the clocks' prior,
    ``drift_claimed``: the map's drift otherwise held at 0 or the edges' centroid)."""
    return res.drift_identified if hasattr(res, "drift_identified") else res.drift_claimed


def run_signal(seed, args, limits) -> list[dict]:
    clocks = session_clocks(seed, args.seconds, args.exposure, args.led_ppm, args.flash_period)
    mi = mocap_import(clocks)
    rng = np.random.default_rng([seed, 17])
    rows = []
    for cam in ("Cam1", "Cam2", "Cam3", "Cam4"):
        s = led_signal(clocks, rng)
        if args.bird_over_led:
            s = bird_over_switch_on(s, clocks, rng)
        try:
            res, _ = sync_on_signal(s, clocks.video_fps, cam, mi, limits)
        except EmptyResultError as exc:
            rows.append({"seed": seed, "camera": cam, "refused": str(exc)})
            continue
        rows.append({"seed": seed, "camera": cam, **errors(res, clocks)})
    return rows


def run_video(seed, args, limits, work: Path) -> list[dict]:
    out = work / f"s{seed}"
    if not (out / "raw").exists():
        cmd = [sys.executable, "-m", "pop3d", "synth", str(out), "--raw", "--birds", "2", "--seconds",
               str(args.seconds), "--seed", str(seed), "--resolution", args.resolution]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if r.returncode:
            sys.exit(f"synth failed: {r.stderr[-800:]}")
    seq = next(out.glob("Pigeon*/Sequence*"))
    c = json.loads((seq / "GroundTruth" / "truth.json").read_text())["clocks"]
    clocks = Clocks(**{k: (tuple(v) if k == "flash_times" else v) for k, v in c.items()
                       if k in Clocks.__dataclass_fields__})
    raw = next((out / "raw").iterdir())
    from pop3d.species import default_species

    mi, _ = mocap_step(next((raw / "mocap").glob("*.csv")), default_species(), limits)
    rows = []
    for video in sorted((raw / "videos").glob("*.mp4")):
        cam = video.stem.rsplit("-", 1)[1]
        res, _, rep = sync_step(video, cam, mi, "auto", limits)
        rows.append({"seed": seed, "camera": cam, "led_box": rep.figures["led_box"], **errors(res, clocks)})
    return rows


def _fmt(v, spec=".1f"):
    return "-" if v is None else format(v, spec)


def summary(rows) -> dict:
    refused = sum("refused" in r for r in rows)
    rows = [r for r in rows if "refused" not in r]
    flash = np.abs(np.concatenate([r["flash_ms"] for r in rows]))
    edge = np.array([r["edge_drift_err_ppm"] for r in rows if r["edge_drift_err_ppm"] is not None])
    sd = np.array([r["edge_drift_sd_ppm"] for r in rows if r["edge_drift_sd_ppm"] is not None])
    claimed = [r["drift_err_ppm"] for r in rows if r["drift_identified"]]
    err = np.array([r["drift_err_ppm"] for r in rows])
    z = np.array([r["drift_err_ppm"] / r["drift_sd_ppm"] for r in rows if r.get("drift_sd_ppm")])
    return {"cameras": len(rows), "flashes": int(flash.size), "max_flash_ms": float(flash.max()),
            "share_within_2ms": float(np.mean(flash <= 2.0)), "p95_flash_ms": float(np.percentile(flash, 95)),
            "edge_drift_err_sd_ppm": float(np.sqrt(np.mean(edge ** 2))) if edge.size else None,
            "edge_drift_sd_reported_ppm": float(np.mean(sd)) if sd.size else None,
            "claimed": len(claimed), "max_claimed_err_ppm": float(np.max(np.abs(claimed))) if claimed else None,
            "drift_within_20ppm": float(np.mean(np.abs(err) <= 20.0)),
            "drift_err_rms_ppm": float(np.sqrt(np.mean(err ** 2))), "drift_err_max_ppm": float(np.max(np.abs(err))),
            "drift_z_rms": float(np.sqrt(np.mean(z ** 2))) if z.size else None,
            "truth_outside_window": sum(r["truth_in_window"] is False for r in rows), "refused": refused}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="1000-1009", help="A-B or a,b,c")
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--exposure", type=float, default=1.0, help="simulated shutter, share of the frame period")
    p.add_argument("--assume-exposure", type=float, default=None, help="what the sync assumes (default: --exposure)")
    p.add_argument("--led-ppm", type=float, default=None, help="LED clock error, ppm (default: drawn, +-2000)")
    p.add_argument("--flash-period", type=float, default=5.0, help="LED period, s (signal model only; synth: 5)")
    p.add_argument("--bird-over-led", action="store_true", help="signal model: a bird over the LED at one "
                   "switch-on per camera")
    p.add_argument("--video", action="store_true", help="render pop3d synth --raw sessions (slow)")
    p.add_argument("--resolution", default="640x360")
    p.add_argument("--work", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None, help="also write every row here")
    args = p.parse_args(argv)
    a, _, b = args.seeds.partition("-")
    seeds = list(range(int(a), int(b) + 1)) if b else [int(x) for x in args.seeds.split(",")]
    assumed = args.exposure if args.assume_exposure is None else args.assume_exposure
    limits = replace(Limits(), exposure=assumed)
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-sync-"))
    rows = []
    print(f"{'seed':>5} {'cam':4} {'edges':>5} {'window ms':>9} {'max |flash| ms':>14} {'drift':>10} "
          f"{'edge fit: err':>13} {'sd':>5} {'half':>6}  flashes (ms)")
    for seed in seeds:
        got = run_video(seed, args, limits, work) if args.video else run_signal(seed, args, limits)
        for r in got:
            if "refused" in r:
                print(f"{r['seed']:>5} {r['camera']:4} REFUSED: {r['refused']}")
                continue
            f = np.abs(r["flash_ms"])
            drift = f"{r['drift_err_ppm']:+.1f}{'' if r['drift_identified'] else '?'}"
            win = "-" if r["window_ms"] is None else f"{r['window_ms']:.1f}{'' if r['truth_in_window'] else '!'}"
            print(f"{r['seed']:>5} {r['camera']:4} {r['n_edges']:>5} {win:>9} {f.max():>14.2f} {drift:>10} "
                  f"{_fmt(r['edge_drift_err_ppm'], '+.1f'):>13} {_fmt(r['edge_drift_sd_ppm']):>5} "
                  f"{_fmt(r['edge_drift_halfwidth_ppm']):>6}  " + " ".join(f"{x:+.2f}" for x in r["flash_ms"]))
        rows += got
    s = summary(rows)
    print(f"\n{args.seconds:g} s, flashes every {args.flash_period:g} s, {len(seeds)} seeds, exposure {args.exposure:g} (assumed {assumed:g}), LED clock "
          f"{'drawn' if args.led_ppm is None else f'{args.led_ppm:+g} ppm'}"
          f"{', rendered videos ' + args.resolution if args.video else ', LED signal model'}:")
    print(f"  flashes {s['flashes']} on {s['cameras']} cameras: largest error {s['max_flash_ms']:.2f} ms, "
          f"p95 {s['p95_flash_ms']:.2f} ms, {100 * s['share_within_2ms']:.1f} % within 2 ms")
    print(f"  drift from the edges: error sd {_fmt(s['edge_drift_err_sd_ppm'])} ppm over the seeds, reported sd "
          f"{_fmt(s['edge_drift_sd_reported_ppm'])} ppm (mean); identified on {s['claimed']} cameras, largest "
          f"identified error {_fmt(s['max_claimed_err_ppm'])} ppm")
    print(f"  the map's drift (identified or not, marked ?): {100 * s['drift_within_20ppm']:.1f} % within 20 ppm, "
          f"error rms {s['drift_err_rms_ppm']:.1f} ppm, largest {s['drift_err_max_ppm']:.1f} ppm; error / reported "
          f"1-sigma rms {_fmt(s['drift_z_rms'], '.2f')}")
    print(f"  cameras whose true offset leaves the window the edges allow (marked !): {s['truth_outside_window']}")
    print(f"  cameras refused: {s['refused']}")
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows,
                                         "summary": s}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
