"""Time ``pop3d synth``: the issue's target is a 20 s, 3-bird, 960x540 session with
video in <= 30 s on the 2-core reference machine.

Usage::

    .venv/bin/python benchmarks/bench_synth.py [--birds 3] [--seconds 20]
        [--resolution 960x540] [--no-video] [--workers N] [--out DIR] [--memory]

Prints wall-clock and CPU time (this process and its render workers) and the
per-stage timings that the generator records. ``--memory``: the peak resident set
(``VmHWM``, decimal GB) of the whole synthesis and of each of its phases (the peak
is reset at the start of every phase through ``/proc/self/clear_refs``; Linux only),
e.g. ``--birds 10 --seconds 1200 --no-video --resolution 3840x2160`` against the 4 GB goal.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path


def _cpu() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


#: the functions of pop3d.synth.session timed as phases by --memory, in the order they run
PHASES = ("simulate_motion", "simulate_mocap", "published_annotation", "true_annotation", "session_visibility",
          "bird_primitives", "visibility", "simulate_detector", "write_published", "write_side_files",
          "write_predictions", "write_ground_truth")


def _vm(key: str) -> float:
    """``VmHWM`` or ``VmRSS`` of this process, decimal GB."""
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024 / 1e9
    raise RuntimeError(f"no {key} in /proc/self/status (Linux only)")


def phase_peaks() -> list:
    """Wrap the session's phase functions; returns the list that fills with (phase, peak GB, after GB)."""
    import pop3d.synth.session as session

    rows: list = []

    def wrap(name, fn):
        def run(*args, **kwargs):
            rows.append(("before " + name, _vm("VmHWM"), _vm("VmRSS")))   # the peak since the last phase
            with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
                fh.write("5")                                   # reset VmHWM to the current RSS
            out = fn(*args, **kwargs)
            rows.append((name, _vm("VmHWM"), _vm("VmRSS")))
            return out
        return run

    for name in PHASES:
        if hasattr(session, name):
            setattr(session, name, wrap(name, getattr(session, name)))
    return rows


def main() -> None:
    from pop3d.synth import run_synthesis

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--birds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--resolution", default="960x540")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-video", action="store_true")
    ap.add_argument("--workers", type=int, default=2, help="render processes (the CLI default)")
    ap.add_argument("--out", type=Path, default=None, help="keep the output here")
    ap.add_argument("--memory", action="store_true", help="peak RSS of the synthesis and of each phase")
    a = ap.parse_args()
    rows = phase_peaks() if a.memory else None
    w, h = (int(v) for v in a.resolution.split("x"))
    out = a.out or Path(tempfile.mkdtemp(prefix="bench_synth_"))
    t0, c0 = time.perf_counter(), _cpu()
    seq, summary = run_synthesis(out, birds=a.birds, seconds=a.seconds, seed=a.seed, resolution=(w, h),
                                 video=not a.no_video, progress=False, workers=a.workers)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    size_mb = sum(p.stat().st_size for p in seq.rglob("*") if p.is_file()) / 1e6
    print(f"pop3d synth: {a.birds} birds, {summary['video_frames']} frames x 4 cameras, {w}x{h}, "
          f"video={'no' if a.no_video else 'yes'}")
    print(f"  wall {wall:.1f} s, CPU {cpu:.1f} s (load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores), output {size_mb:.1f} MB")
    print("  stages: " + json.dumps(summary["timings"]))
    if rows is not None:
        total = max([peak for _, peak, _ in rows] + [_vm("VmHWM")])
        print(f"  peak RSS {total:.2f} GB (goal <= 4 GB); by phase (peak during it / RSS after it, GB):")
        for name, peak, after in rows:
            if not name.startswith("before ") or peak > after + 0.05:   # a gap between phases that peaked
                print(f"    {name:28s} {peak:6.2f} / {after:6.2f}")
    if a.out is None:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
