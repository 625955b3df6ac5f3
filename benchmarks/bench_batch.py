"""Batch figures: scheduler overhead per task, and throughput of `pop3d batch` with 1 and 2 workers.

    python benchmarks/bench_batch.py [--sequences 4 --seconds 4 --birds 1] [--trivial 500] [--keep DIR]
    python benchmarks/bench_batch.py --memory [--seconds 1200 --birds 10] [--keep DIR]
    python benchmarks/bench_batch.py --memory --root ROOT [--steps run,qa] [--formats coco,dlc] [--from-workspace]

1. Start a LocalCluster of 2 worker processes (timed), run ``--trivial`` no-op tasks
   through it: the scheduler's own cost per task.
2. Synthesise a root of ``--sequences`` sequences (960x540, no video) with simulated
   clicks, then run the steps run, qa and gapfill over it with 1 and then 2 workers
   (``force``: every task runs), and once more with every task up to date (the cost of
   the resumption check). Prints wall time, tasks per minute, and the median wall and
   CPU seconds of each step's task (CPU time is the robust figure on a loaded machine).

``--memory``: the peak memory of one task of a long sequence (default 36,000 frames, 20 min at
29.97 fps, 10 birds, no video). One sequence is synthesised with simulated clicks, then each
task (run, qa, gapfill, and one export shard + merge per format, labels only, every frame of
the published keypoints) runs alone
on a LocalCluster of one worker process that is restarted before every task; the worker's
peak resident set size (``VmHWM``, Dask's own runtime included; decimal MB) is printed per
task against the 2 GB (2,000 MB) goal. ``--root`` measures an existing root instead (e.g. a copy
of a 36k-frame session with clicks: ``run`` rewrites its workspace); ``--from-workspace`` exports
what ``run`` wrote there instead of the published keypoints.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path


def _noop(i):
    return i


def scheduler_overhead(n: int) -> dict:
    from pop3d.batch.cluster import open_cluster

    t0 = time.perf_counter()
    with open_cluster(None, 2, "auto") as cl:
        client = cl.client
        client.wait_for_workers(2)
        start = time.perf_counter() - t0
        client.gather(client.map(_noop, range(20)))          # warm the workers
        t1 = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        per = (time.perf_counter() - t1) / n
    return {"cluster_start_s": round(start, 2), "trivial_tasks": n, "ms_per_task": round(1e3 * per, 2)}


def make_root(folder: Path, n: int, seconds: float, birds: int) -> Path:
    from pop3d.pipeline.simulate import annotate_sim
    from pop3d.pipeline.steps import open_context
    from pop3d.synth import run_synthesis

    root = folder / "root"
    for k in range(1, n + 1):
        seq, _ = run_synthesis(root, birds=birds, seconds=seconds, seed=k, resolution=(960, 540), video=False,
                               progress=False, sequence=k)
        annotate_sim(open_context(seq), 5, 2.0, 0)
    return root


def batch_run(root: Path, workers: int, force: bool) -> dict:
    from pop3d.batch.cluster import check_workers, open_cluster
    from pop3d.batch.plan import plan_tasks
    from pop3d.batch.runner import run_batch

    tasks = plan_tasks(root, ["run", "qa", "gapfill"], {"run": {"time_offset": "auto"}})
    t0 = time.perf_counter()
    with open_cluster(None, workers, "auto") as cl:
        check_workers(cl, root)
        t1 = time.perf_counter()
        res = run_batch(cl.client, tasks, force=force, progress=False)
        wall = time.perf_counter() - t1
    total = time.perf_counter() - t0
    steps = ("run", "qa", "gapfill")
    per_step = {s: round(statistics.median(r["seconds"] for r in res if r["step"] == s), 2) for s in steps}
    cpu_step = {s: round(statistics.median(r["cpu_s"] for r in res if r["step"] == s), 2) for s in steps}
    status = {s: sum(r["status"] == s for r in res) for s in ("done", "skipped", "failed")}
    return {"workers": workers, "tasks": len(res), "status": status, "tasks_wall_s": round(wall, 1),
            "with_cluster_s": round(total, 1), "tasks_per_min": round(60 * len(res) / wall, 1),
            "median_task_s": per_step, "median_task_cpu_s": cpu_step,
            "sum_task_cpu_s": round(sum(r["cpu_s"] for r in res), 1)}


def _peak_rss_mb() -> float:
    """Peak resident set of this process since it started (``VmHWM``; ``ru_maxrss`` would
    include the parent's peak, which Linux carries over a fork and exec)."""
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024 / 1e6         # kB (KiB) -> decimal MB
    raise RuntimeError("no VmHWM in /proc/self/status (Linux only)")


def memory_per_task(folder: Path, seconds: float, birds: int, limit_mb: float = 2000.0, root: Path | None = None,
                    steps=("run", "qa", "gapfill"), formats=None, published: bool = True) -> list[dict]:
    """Peak RSS of a fresh worker running each task of one long sequence (see the module docstring).

    ``root``: an existing dataset root (never synthesised; its workspaces are written by ``run``).
    ``formats``: export formats (default every batch-exportable one, ``pop3d.export.run.FORMATS``).
    ``published``: export shards from an empty workspace (the published keypoints of every frame);
    False: from the sequences' own workspaces (what ``run`` wrote).
    """
    from pop3d.batch.cluster import open_cluster
    from pop3d.batch.plan import plan_tasks
    from pop3d.batch.tasks import run_task
    from pop3d.export.run import ExportOptions
    from pop3d.export.run import FORMATS
    from pop3d.export.shards import options_to_dict

    root = root or folder / "root"
    if not root.is_dir():
        t0 = time.perf_counter()
        make_root(folder, 1, seconds, birds)
        print(f"root: 1 sequence x {seconds:g} s x {birds} birds, made in {time.perf_counter() - t0:.0f} s", flush=True)
    else:                                                   # a root made earlier (--keep): clicks if missing
        from pop3d.batch.plan import sequence_folders
        from pop3d.pipeline.simulate import annotate_sim
        from pop3d.pipeline.steps import open_context

        for seq in sequence_folders(root):
            if not any((seq / "POP3DAP_Data" / "Data").glob("*.annotations.csv")):
                annotate_sim(open_context(seq), 5, 2.0, 0)
    plans = [plan_tasks(root, list(steps), {"run": {"time_offset": "auto"}})] if steps else []
    for fmt in FORMATS if formats is None else formats:
        opt = options_to_dict(ExportOptions(fmt, folder / f"export-{fmt}", images=None, hash_videos=False))
        # an empty workspace: the published keypoints of every frame, whatever the template placed
        ws_root = folder / "export-workspaces" if published else None
        plans.append(plan_tasks(root, ["export"], {"export": {"options": opt}}, ws_root))
    rows = []
    for tasks in plans:
        for t in tasks:                     # a fresh worker per task: its peak is this task's
            with open_cluster(None, 1, f"{int(limit_mb * 4)}MB") as cl:   # far above the goal: never killed
                client = cl.client
                client.wait_for_workers(1)
                base = max(client.run(_peak_rss_mb).values())
                res = client.submit(run_task, {**t, "force": True}, pure=False).result()
                peak = max(client.run(_peak_rss_mb).values())
            label = t["step"] if t["step"] not in ("export", "export-merge") else \
                f"{t['step']} {t['params']['options']['format']}"
            rows.append({"task": label, "status": res["status"], "error": res["error"] or res["reason"],
                         "seconds": res["seconds"], "idle_worker_mb": round(base), "peak_mb": round(peak),
                         "under_goal": peak < limit_mb})
            print("memory:", rows[-1], flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--birds", type=int, default=1)
    ap.add_argument("--trivial", type=int, default=500)
    ap.add_argument("--keep", type=Path, help="build the root in this folder (default: a temporary one)")
    ap.add_argument("--memory", action="store_true",
                    help="peak memory per task of one long sequence (use with --seconds 1200 --birds 10)")
    ap.add_argument("--root", type=Path, help="--memory: an existing dataset root (its workspaces are written)")
    ap.add_argument("--steps", default="run,qa,gapfill", help="--memory: pipeline steps measured (default %(default)s)")
    ap.add_argument("--formats", help="--memory: export formats, comma-separated (default every one)")
    ap.add_argument("--from-workspace", action="store_true",
                    help="--memory: export what run wrote in the workspaces (default: the published keypoints)")
    args = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")
    if args.memory:
        with tempfile.TemporaryDirectory(prefix="pop3d-bench-mem-") as tmp:
            rows = memory_per_task(args.keep or Path(tmp), args.seconds, args.birds, root=args.root,
                                   steps=[x for x in args.steps.split(",") if x],
                                   formats=args.formats.split(",") if args.formats else None,
                                   published=not args.from_workspace)
        worst = max(rows, key=lambda r: r["peak_mb"])
        print(f"largest: {worst['task']} {worst['peak_mb']} MB; every task under 2 GB (2,000 MB): "
              f"{all(r['under_goal'] for r in rows)}")
        print(f"load average at end: {os.getloadavg()[0]:.1f}")
        return
    print("scheduler:", scheduler_overhead(args.trivial), flush=True)
    with tempfile.TemporaryDirectory(prefix="pop3d-bench-batch-") as tmp:
        folder = args.keep or Path(tmp)
        t0 = time.perf_counter()
        root = make_root(folder, args.sequences, args.seconds, args.birds)
        print(f"root: {args.sequences} sequences x {args.seconds:g} s x {args.birds} bird(s), "
              f"made in {time.perf_counter() - t0:.1f} s", flush=True)
        for workers in (1, 2):
            print("batch:", batch_run(root, workers, force=True), flush=True)
        print("up to date:", batch_run(root, 2, force=False), flush=True)
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
