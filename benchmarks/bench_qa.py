"""Whole-sequence QA time and memory: 36,000 frames (20 min at 30 fps), 10 birds, 4 cameras.

Three modes:

    python benchmarks/bench_qa.py [--frames 36000] [--birds 10] [--write]
    python benchmarks/bench_qa.py --sequence SEQ [--profile OUT.prof]
    python benchmarks/bench_qa.py --worker ROOT

1. (default) Builds the arrays directly (smooth random walks seen by the synthetic 4K rig,
   detector noise 3 px with 3 % gross errors, mo-cap residuals with 3 % faults), then times
   :func:`pop3d.qa.report.run_qa` and, with ``--write``, :func:`pop3d.qa.step.write_qa_outputs`
   (flags.csv, 4 filtered CSVs, JSON, plots) into a temporary folder.
2. ``--sequence SEQ``: runs the QA step of ``pop3d qa SEQ`` (:func:`pop3d.qa.step.qa_steps`, in this
   process; it writes SEQ's ``POP3DAP_Data/QA``) and prints, after each phase, the wall and CPU
   seconds (user + sys of every thread: the figure to compare on a loaded machine) and the
   peak resident set (``VmHWM``). ``--profile`` also writes a cProfile (CPU-time clock).
3. ``--worker ROOT``: the ``qa`` task of every sequence of ROOT (``pop3d batch ROOT --steps qa``'s
   task) alone on a fresh LocalCluster of one worker process; prints the worker's peak
   resident set (Dask's runtime included) against issue 16's 2 GB per worker.

On the 36k-frame session of ``pop3d synth --birds 10 --seconds 1200 --no-video`` (after
``annotate-sim`` and ``run``), compare with ``benchmarks/bench_e2e.py --seconds 1200 --steps qa``,
which times the ``pop3d qa`` command as its own process.
"""

from __future__ import annotations

import argparse
import os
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


def _peak_gib() -> float:
    """This process's peak resident set, GiB (``VmHWM``)."""
    with open("/proc/self/status", encoding="ascii") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:")) / 2**20


def phases(sequence: Path, profile: Path | None) -> None:
    """Wall, CPU and peak RSS after each phase of the QA step (mode 2)."""
    import cProfile

    from pop3d.qa.heap import one_malloc_arena
    from pop3d.qa.step import qa_steps

    one_malloc_arena()  # as `pop3d qa` does

    prof = cProfile.Profile(time.process_time) if profile else None
    t0, c0 = time.perf_counter(), time.process_time()
    gen = qa_steps(sequence)
    if prof:
        prof.enable()
    label = "start"
    while True:
        try:
            _, message = next(gen)
        except StopIteration as stop:
            outcome, message = stop.value, "done"
        print(f"{time.perf_counter() - t0:7.1f} s wall {time.process_time() - c0:7.1f} s CPU "
              f"{_peak_gib():6.2f} GiB peak  after: {label}", flush=True)
        if message == "done":
            break
        label = message
    if prof:
        prof.disable()
        prof.dump_stats(profile)
    print(f"{len(outcome.result.flags)} flag rows; load average {os.getloadavg()[0]:.1f}")


def worker_peak(root: Path) -> None:
    """Peak RSS of a fresh Dask worker running each sequence's qa task (mode 3)."""
    from pop3d.batch.cluster import open_cluster
    from pop3d.batch.plan import plan_tasks
    from pop3d.batch.tasks import run_task

    for task in plan_tasks(root, ["qa"], {}):
        with open_cluster(None, 1, "8GB") as cl:                       # far above the goal: never killed
            cl.client.wait_for_workers(1)
            idle = max(cl.client.run(_peak_gib).values())
            c0 = time.perf_counter()
            res = cl.client.submit(run_task, {**task, "force": True}, pure=False).result()
            peak = max(cl.client.run(_peak_gib).values())
        print(f"{task['sequence']}: qa task {res['status']} {res['error'] or ''} in "
              f"{time.perf_counter() - c0:.1f} s; worker idle {idle:.2f} GiB, peak {peak:.2f} GiB "
              f"({'under' if peak * 2**30 < 2e9 else 'OVER'} 2 GB); load average {os.getloadavg()[0]:.1f}",
              flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=36_000)
    ap.add_argument("--birds", type=int, default=10)
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--sequence", type=Path, help="time the QA step of this sequence, phase by phase")
    ap.add_argument("--profile", type=Path, help="with --sequence: write a cProfile (CPU clock) here")
    ap.add_argument("--worker", type=Path, help="peak RSS of the batch qa task of every sequence of this root")
    args = ap.parse_args()
    if args.sequence:
        return phases(args.sequence, args.profile)
    if args.worker:
        return worker_peak(args.worker)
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
