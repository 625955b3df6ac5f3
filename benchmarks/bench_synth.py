"""Time ``pop3d synth``: the issue's target is a 20 s, 3-bird, 960x540 session with
video in <= 30 s on the 2-core reference machine.

Usage::

    .venv/bin/python benchmarks/bench_synth.py [--birds 3] [--seconds 20]
        [--resolution 960x540] [--no-video] [--workers N] [--out DIR]

Prints wall-clock and CPU time (this process and its render workers) and the
per-stage timings that the generator records.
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
    a = ap.parse_args()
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
    if a.out is None:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
