"""Pipeline figures: speed (propagation, CSV writing, triangulation, memory) and accuracy.

    python benchmarks/bench_pipeline.py speed [--frames 36000 --birds 10] [--loop-frames N]
    python benchmarks/bench_pipeline.py accuracy [--seeds 20 --frames 5 --birds 3 --seconds 10]
    python benchmarks/bench_pipeline.py residual [--displacement 3]

``speed`` propagates F frames x B birds x 17 points x 4 cameras (4K, distortion,
published boxes), then times a per-frame Python loop over the same data (the
same maths called frame by frame; ``--loop-frames`` times it on the first N
frames and scales up), writes the published CSVs, and triangulates 100,000
points in 4 views. ``accuracy`` synthesises sessions (4K, no video), simulates
clicks, runs the pipeline and prints the validation metrics over seeds.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _rig():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from pipeline_rig import rig

    return rig()


def _poses(F, B, rng):
    from pop3d.geometry import rodrigues_to_matrix
    from pop3d.pipeline.poses import PoseSeries

    R = rodrigues_to_matrix(rng.normal(0, 1, (F, B, 2, 3)))
    t = np.stack([rng.uniform(-900, 900, (F, B, 2)), rng.uniform(-300, 1700, (F, B, 2)),
                  rng.uniform(100, 250, (F, B, 2))], -1)
    return PoseSeries([f"{i}_0107" for i in range(B)], ["bp", "hd"], np.arange(F, dtype=float), R, t,
                      np.zeros((F, B, 2)), np.full((F, B, 2), 4))


def _peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def speed(args):
    from pop3d.pipeline.outputs import write_annotation
    from pop3d.pipeline.propagate import propagate
    from pop3d.pipeline.triangulate import triangulate_points
    from pop3d.species import default_species

    sp, cams, rng = default_species(), _rig(), np.random.default_rng(0)
    poses = _poses(args.frames, args.birds, rng)
    bp = rng.normal(0, 50, (args.birds, 17, 3))
    base = _peak_mb()
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (CPU time is shown too: "
          "wall time on a shared machine depends on the other jobs)")
    t0, c0 = time.perf_counter(), time.process_time()
    prop = propagate(poses, bp, sp, cams)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    arrays = sum(a.nbytes for a in (prop.points3d, prop.points2d, prop.visible, prop.bbox)) / 2**30
    print(f"propagation: {args.frames} frames x {args.birds} birds x 17 points x 4 cameras in {dt:.2f} s wall "
          f"({dc:.2f} s CPU) = {args.frames / dt:,.0f} frames/s; arrays {arrays:.2f} GiB, "
          f"peak RSS {_peak_mb() / 1024:.2f} GiB (+{(_peak_mb() - base) / 1024:.2f})")
    n = min(args.loop_frames or args.frames, args.frames)
    sub = type(poses)(poses.birds, poses.bodies, poses.frames[:1], poses.R[:1], poses.t[:1],
                      poses.residual[:1], poses.n_markers[:1])
    t0, c0 = time.perf_counter(), time.process_time()
    for f in range(n):
        sub.R, sub.t = poses.R[f:f + 1], poses.t[f:f + 1]
        propagate(sub, bp, sp, cams, chunk=1)
    loop = (time.perf_counter() - t0) * args.frames / n
    loopc = (time.process_time() - c0) * args.frames / n
    print(f"per-frame loop (same maths frame by frame{'' if n == args.frames else f', {n} frames scaled'}): "
          f"{loop:.1f} s wall ({loopc:.1f} s CPU) = {args.frames / loop:,.0f} frames/s; vectorised is "
          f"{loop / dt:.0f}x faster (CPU {loopc / dc:.0f}x)")
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        files = write_annotation(tmp, "Seq", [c.name for c in cams], prop)
        dw, dwc = time.perf_counter() - t0, time.process_time() - c0
        size = sum(f.stat().st_size for f in files) / 2**20
    print(f"CSV writing (12 files, {size:,.0f} MiB, 3D encoded once): {dw:.1f} s wall ({dwc:.1f} s CPU)")
    from pipeline_rig import arena_points, cv_project

    X = arena_points(100_000, rng)
    px = np.array([cv_project(c, X) for c in cams]) + rng.normal(0, 1.0, (4, 100_000, 2))
    t0, c0 = time.perf_counter(), time.process_time()
    triangulate_points(px, cams, refine=False, robust=False)
    dl, dlc = time.perf_counter() - t0, time.process_time() - c0
    t0 = time.perf_counter()
    triangulate_points(px, cams)
    dr = time.perf_counter() - t0
    print(f"triangulation of 100,000 points in 4 views: linear stage (undistortion + DLT + flags) {dl:.2f} s wall "
          f"({dlc:.2f} s CPU) = {1e5 / dl:,.0f} points/s; with refinement and robust step {dr:.2f} s = {1e5 / dr:,.0f} points/s")
    from pop3d.pipeline.kabsch import kabsch

    meas = rng.normal(0, 15, (120_000, 4, 3))
    meas[rng.random((120_000, 4)) < 0.02] = np.nan
    t0, c0 = time.perf_counter(), time.process_time()
    kabsch(rng.normal(0, 15, (4, 3)), meas)
    print(f"Kabsch fit of one body over 120,000 mo-cap frames (2% markers missing): "
          f"{time.perf_counter() - t0:.2f} s wall ({time.process_time() - c0:.2f} s CPU)")
    print(f"peak RSS {_peak_mb() / 1024:.2f} GiB")


def accuracy(args):
    from pop3d.cli import main as cli
    from pop3d.synth import synthesize

    rows = []
    for seed in range(args.seeds):
        with tempfile.TemporaryDirectory() as tmp:
            seq = synthesize(tmp, birds=args.birds, seconds=args.seconds, seed=seed, video=False, progress=False)
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                cli(["annotate-sim", str(seq), "--frames", str(args.frames), "--noise-px", str(args.noise_px),
                     "--seed", str(seed), "--json"])
                cli(["run", str(seq), "--json", "--smooth", str(args.smooth)])
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                cli(["validate", str(seq), "--json"])
            res = json.loads(buf.getvalue())
            rows.append(res)
            t, p = res["template"], res["propagation"]
            print(f"seed {seed}: template max RMSE {t['rmse_mm_max']} mm coverage {t['coverage90']} "
                  f"placed {t['placed']}/{t['keypoints']}; 2D {p['rmse_2d_px_clean']} px, 3D {p['rmse_3d_mm_clean']} mm; "
                  f"pose ratio {res['poses']['worst_ratio']}", file=sys.stderr)
    names = list(rows[0]["template"]["rmse_mm"])
    err = np.array([[r["template"]["rmse_mm"][n] if r["template"]["rmse_mm"][n] is not None else np.nan
                     for n in names] for r in rows])
    print(f"template RMSE per keypoint over {args.seeds} seeds x {args.birds} birds ({args.frames} frames, "
          f"{args.noise_px} px clicks), mm:")
    for n, v in zip(names, np.sqrt(np.nanmean(err**2, axis=0))):
        print(f"  {n:18s} {v:.2f}")
    cov = [r["template"]["coverage90"] for r in rows if r["template"]["coverage90"] is not None]
    print(f"90% interval coverage: {np.mean(cov):.3f}")
    for key in ("rmse_2d_px_clean", "rmse_3d_mm_clean", "rmse_3d_mm_markers_clean"):
        v = np.array([r["propagation"][key] for r in rows])
        print(f"propagation {key}: mean {v.mean():.3f}, max {v.max():.3f}")
    w = [r["poses"]["worst_ratio"] for r in rows]
    print(f"pose error ratio vs exact fit of the true template: worst {max(w):.3f}")


def residual(args):
    """Fit residual of frames with one marker displaced by 3 mm vs the clean 99th percentile."""
    from pop3d.geometry import rodrigues_to_matrix
    from pop3d.pipeline.kabsch import kabsch

    rng = np.random.default_rng(0)
    tmpl = np.array([[0, 0, 0], [23.4, 0, 0], [5, 30, 0], [10, 12, 25.0]])
    tmpl -= tmpl.mean(0)
    T = 20000
    R = rodrigues_to_matrix(rng.normal(0, 1, (T, 3)))
    true = np.einsum("tij,mj->tmi", R, tmpl) + rng.normal(0, 500, (T, 1, 3))
    for sig in (0.05, 0.1, 0.2, 0.3):
        meas = true + rng.normal(0, sig, true.shape)
        p99 = np.percentile(kabsch(tmpl, meas).residual, 99)
        d = rng.normal(size=(T, 3))
        bad = meas.copy()
        bad[np.arange(T), rng.integers(0, 4, T)] += args.displacement * d / np.linalg.norm(d, axis=1, keepdims=True)
        r = kabsch(tmpl, bad).residual / p99
        print(f"jitter {sig} mm/axis: clean p99 {p99:.3f} mm; {args.displacement} mm displacement gives "
              f"residual / p99: min {r.min():.2f}, 1st pct {np.percentile(r, 1):.2f}, median {np.median(r):.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="mode", required=True)
    s = sub.add_parser("speed")
    s.add_argument("--frames", type=int, default=36000)
    s.add_argument("--birds", type=int, default=10)
    s.add_argument("--loop-frames", type=int, default=None)
    a = sub.add_parser("accuracy")
    a.add_argument("--seeds", type=int, default=20)
    a.add_argument("--frames", type=int, default=5)
    a.add_argument("--birds", type=int, default=3)
    a.add_argument("--seconds", type=float, default=10.0)
    a.add_argument("--noise-px", type=float, default=2.0)
    a.add_argument("--smooth", type=float, default=0.0)
    r = sub.add_parser("residual")
    r.add_argument("--displacement", type=float, default=3.0)
    args = ap.parse_args()
    {"speed": speed, "accuracy": accuracy, "residual": residual}[args.mode](args)


if __name__ == "__main__":
    main()
