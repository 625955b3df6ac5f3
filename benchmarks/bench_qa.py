"""Whole-sequence QA time: 36,000 frames (20 min at 30 fps), 10 birds, 4 cameras.

Run: .venv/bin/python benchmarks/bench_qa.py [--frames 36000] [--birds 10] [--write]
Builds the arrays directly (smooth random walks seen by the synthetic 4K rig,
detector noise 3 px with 3 % gross errors, mo-cap residuals with 3 % faults),
then times :func:`pop3d.qa.report.run_qa` and, with ``--write``, :func:`pop3d.qa.step.write_qa_outputs`
(flags.csv, 4 filtered CSVs, JSON, plots) into a temporary folder.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pop3d.qa.mocapqa import MocapQuality
from pop3d.qa.predictions import Predictions
from pop3d.qa.report import run_qa
from pop3d.qa.step import write_qa_outputs
from pop3d.sequence import Sequence
from pop3d.species import default_species
from pop3d.synth.rig import make_rig
from pop3d.workspace import Workspace


def _scene(F: int, B: int, rng):
    sp = default_species()
    cams = make_rig(rng)
    P = sp.n_points
    walk = np.cumsum(rng.normal(0, 3.0, (F, B, 1, 3)), axis=0)
    walk[..., 2] = 0
    start = np.stack([rng.uniform(-1200, 1200, B), rng.uniform(-900, 2400, B), np.full(B, 150.0)], -1)
    offsets = rng.normal(0, 40, (1, B, P, 3))
    pts3 = start[None, :, None] + np.clip(walk, -800, 800) + offsets
    p2 = np.stack([cam.project(pts3) for cam in cams])
    return sp, cams, pts3, p2


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=36_000)
    ap.add_argument("--birds", type=int, default=10)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    sp, cams, pts3, p2 = _scene(args.frames, args.birds, rng)
    kp = sp.keypoint_point_index
    pred = p2[:, :, :, kp] + rng.normal(0, 3.0, p2[:, :, :, kp].shape)
    gross = rng.random(pred.shape[:-1]) < 0.03
    pred += gross[..., None] * rng.uniform(-120, 120, pred.shape)
    lik = np.where(gross, rng.uniform(0.2, 0.9, gross.shape), rng.uniform(0.85, 1.0, gross.shape))
    F, B = args.frames, args.birds
    seq = Sequence("Sequence1_n10_01072022", Path(tempfile.mkdtemp()), sp, [f"{i}_0107" for i in range(B)],
                   cams, pts3, p2, np.zeros((4, F, B, 4)))
    names = [c.name for c in cams]
    preds = Predictions(pred, lik, tuple(names), tuple(seq.birds), sp.keypoint_names, names)
    res = np.abs(rng.normal(0.35, 0.1, (F, B, 2)))
    res[rng.random(res.shape) < 0.03] += 5.0
    mq = MocapQuality(res, np.abs(rng.normal(0, 0.5, (F, B, 2))), np.arange(F, dtype=float))
    print(f"built {F} frames x {B} birds x 4 cameras in {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    result = run_qa(seq, preds, mq)
    t_run = time.perf_counter() - t0
    print(f"run_qa: {t_run:.1f} s, {len(result.flags)} flag rows "
          f"({result.summary['filtered_percent']}% of units filtered)")
    if args.write:
        t0 = time.perf_counter()
        write_qa_outputs(seq, result, Workspace(seq.path))
        print(f"write_qa_outputs (flags.csv, gesd_filter.csv, 4 x Keypoint2DFiltered, JSON, plots): {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
