"""Accuracy of the QA flags on fresh synthetic sessions, on the points export uses.

Run: .venv/bin/python benchmarks/qa_accuracy.py [--n-seeds 20] [--seeds 11,12] [--birds 3]
     [--seconds 20] [--resolution 960x540] [--frames 6] [--noise-px 0.5]
     [--correlated-rate 0.03] [--points workspace|published] [--gapfill]

Each seed (drawn at random unless ``--seeds``; printed so a run can be repeated):
``pop3d synth --no-video`` (3 % corrupted poses, detector sigma 3 px at 4K with 3 %
independent gross errors), ``pop3d annotate-sim`` and ``pop3d run`` (pop3d's own
propagation, what export uses), then ``run_qa`` twice: with the detector as
simulated (independent errors) and with correlated gross errors added (the same
mistake in every camera: mirrored birds, a bird taken for another; see
:func:`pop3d.synth.detector.correlated_errors`). Scored per (frame, bird, body part)
against ``GroundTruth/faults.csv``: recall on corrupted poses, precision against
the listed faults and against "annotation wrong" (faults or > 10 mm from the
truth), for the reviewer flags (``flags.csv``) and the paper's GESD filter.
Prints every seed and the mean, sd, min, 10th percentile and max over seeds.
``--gapfill`` also runs the paper's gap-fill evaluation (gap seed = session seed)
against the mo-cap-derived points and against the true points.
QA itself reads nothing from ``GroundTruth/``; only this scoring (and the
correlated-error simulation) does.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from pop3d.cli import main as cli
from pop3d.io.dataset import read_sequence
from pop3d.io.metadata import find_sequences
from pop3d.qa.accuracy import flag_accuracy, true_points3d
from pop3d.qa.gapfill_eval import evaluate_gapfill
from pop3d.qa.mocapqa import load_mocap_quality
from pop3d.qa.predictions import load_predictions
from pop3d.qa.report import run_qa
from pop3d.state.session import read_workspace_points
from pop3d.synth import synthesize
from pop3d.synth.detector import correlated_errors

MEASURES = ("recall_corrupted", "recall_wrong", "precision_faulty", "precision_wrong")


def _quiet(argv) -> None:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = cli(argv)
    if rc != 0:
        raise SystemExit(f"pop3d {' '.join(argv)} exited {rc}")


def with_correlated_errors(seq, pred, rate: float, seed: int):
    """The predictions with correlated gross errors laid over them (uses GroundTruth/), and
    (C, F, B, K) bool: every gross error (independent or correlated)."""
    true3 = true_points3d(seq)[:, :, seq.species.keypoint_point_index]
    px = np.stack([cam.project(true3) for cam in seq.cameras])              # (C, F, B, K, 2)
    for c, cam in enumerate(seq.cameras):
        w, h = cam.size
        out = ~((px[c, ..., 0] >= -0.5) & (px[c, ..., 0] <= w - 0.5)
                & (px[c, ..., 1] >= -0.5) & (px[c, ..., 1] <= h - 0.5))
        px[c][out] = np.nan
    with np.load(Path(seq.path) / "GroundTruth" / "predictions_truth.npz") as z:
        sigma, gross = z["sigma_px"], z["gross"]
    sigma = np.broadcast_to(np.nanmin(sigma, axis=-1, keepdims=True), sigma.shape)   # visible
    rng = np.random.default_rng([seed, 7])
    xy, mask = correlated_errors(seq.species, px, sigma, rng, rate)
    mask &= np.isfinite(pred.points_px).all(-1)
    lik = np.where(mask, rng.uniform(0.85, 1.0, mask.shape), pred.likelihood)
    return dataclasses.replace(pred, points_px=np.where(mask[..., None], xy, pred.points_px),
                               likelihood=lik), gross | mask


def one(root: Path, seed: int, args) -> dict:
    seq_dir = synthesize(root, birds=args.birds, seconds=args.seconds, seed=seed, video=False,
                         progress=False, resolution=args.resolution, faults=args.faults)
    path = find_sequences(root)[0]
    if args.points == "workspace":
        _quiet(["annotate-sim", str(seq_dir), "--frames", str(args.frames), "--noise-px",
                str(args.noise_px), "--seed", str(seed)])
        _quiet(["run", str(seq_dir)])
    seq = read_sequence(path)
    if args.points == "workspace":
        p3, p2, box = read_workspace_points(seq)
        seq = dataclasses.replace(seq, points3d=p3, points2d=p2, bbox=seq.bbox if box is None else box)
    pred = load_predictions(path / "Predictions", seq.camera_names, seq.birds,
                            seq.species.keypoint_names, seq.n_frames)
    mocap = load_mocap_quality(seq)
    out = {}
    corr, gross = with_correlated_errors(seq, pred, args.correlated_rate, seed)
    for name, p, g in (("independent", pred, None), ("correlated", corr, gross)):
        res = run_qa(seq, p, mocap)
        out[name] = flag_accuracy(seq, res.flags, filter_flags=res.filter_flags, detector_gross=g)
    if args.gapfill:
        for ref, reference in (("gap_mocap", None), ("gap_truth", true_points3d(seq))):
            ev = evaluate_gapfill(seq.points3d, seq.species, pred, seq.cameras, seed=seed,
                                  reference=reference)
            out[ref], out["methods"] = ev.mean_rmse, ev.methods
    return out


def _spread(values) -> str:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not v.size:
        return "n/a"
    return (f"mean {v.mean():.3f} sd {v.std(ddof=1) if v.size > 1 else 0:.3f} min {v.min():.3f} "
            f"p10 {np.percentile(v, 10):.3f} max {v.max():.3f} (n={v.size})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-seeds", type=int, default=20, help="random seeds to draw (default 20)")
    ap.add_argument("--seeds", help="comma-separated seeds instead (to repeat a run)")
    ap.add_argument("--birds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--resolution", default="960x540")
    ap.add_argument("--faults", type=float, default=0.03)
    ap.add_argument("--frames", type=int, default=6, help="annotate-sim frames (default 6)")
    ap.add_argument("--noise-px", type=float, default=0.5, help="annotate-sim click noise (default 0.5)")
    ap.add_argument("--correlated-rate", type=float, default=0.03,
                    help="share of (frame, bird) with a correlated detector error (default 0.03)")
    ap.add_argument("--points", choices=("workspace", "published"), default="workspace",
                    help="score pop3d's propagation (default, what export uses) or the published points")
    ap.add_argument("--gapfill", action="store_true", help="also the gap-fill evaluation (RMSE mm)")
    args = ap.parse_args()
    args.resolution = tuple(int(v) for v in args.resolution.lower().split("x"))
    if args.seeds:
        seeds = [int(s) for s in args.seeds.split(",")]
    else:
        seeds = [int(s) for s in np.random.default_rng().integers(1000, 1_000_000, args.n_seeds)]
    print("seeds " + ",".join(map(str, seeds)))
    warnings.simplefilter("ignore", RuntimeWarning)
    rows, t0 = [], time.perf_counter()
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            r = one(Path(tmp), seed, args)
        rows.append(r)
        for mode in ("independent", "correlated"):
            a = r[mode]
            line = " ".join(f"{g} {a[g]['flagged']}: " + "/".join(f"{a[g][m]:.2f}" for m in MEASURES)
                            for g in ("combined", "detector", "gesd_filter"))
            print(f"seed {seed} {mode:<11} corrupted {a['n_corrupted']} faulty {a['n_faulty']} "
                  f"wrong {a['n_wrong']} | {line}", flush=True)
        if args.gapfill:
            print(f"seed {seed} gap fill RMSE mm vs mo-cap / truth: " + ", ".join(
                f"{m} {a:.2f}/{b:.2f}" for m, a, b in zip(r["methods"], r["gap_mocap"], r["gap_truth"])))
    print(f"\n{len(seeds)} seeds, {time.perf_counter() - t0:.0f} s; figures: recall on corrupted poses, "
          "recall on 'annotation wrong', precision vs listed faults, precision vs 'annotation wrong'")
    for mode in ("independent", "correlated"):
        print(f"{mode} detector errors" + (f" (+{args.correlated_rate:g} correlated)" if mode == "correlated" else ""))
        for g in ("combined", "detector", "detector_free", "gesd_filter"):
            print(f"  {g}: flagged per seed {_spread([r[mode][g]['flagged'] for r in rows])}")
            for m in MEASURES:
                print(f"    {m:<17} {_spread([r[mode][g][m] for r in rows])}")
        print(f"  gesd_filter detector_error {_spread([r[mode]['gesd_filter']['detector_error'] for r in rows])}")
    if args.gapfill:
        for ref in ("gap_mocap", "gap_truth"):
            for i, m in enumerate(rows[0]["methods"]):
                print(f"{ref} {m:<7} {_spread([r[ref][i] for r in rows])}")


if __name__ == "__main__":
    main()
