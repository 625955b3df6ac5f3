"""CPU and wall time of the template step (``pop3d template``: offset search, solve, tail, files) on a sequence.

    python benchmarks/bench_template_speed.py SEQ [--repeat 2] [--profile]

SEQ is a sequence whose poses are fitted and clicks saved (e.g. a copy of the 36,000-frame
x 10-bird session ``pop3d synth --birds 10 --seconds 1200 --no-video`` after ``run``;
the step rewrites its ``POP3DAP_Data/Data`` template files, so use a copy). The poses and
clicks are read once, outside the timing; each repeat times ``step_template`` alone and
prints CPU and wall seconds, the load average, keypoints placed and the time offset.
``--profile`` prints the 25 most expensive functions of the last repeat (cProfile).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sequence")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args(argv)
    from pop3d.pipeline import steps

    ctx = steps.open_context(Path(args.sequence).resolve())
    store, poses = steps.load_annotations(ctx), steps.load_poses(ctx)
    prof = cProfile.Profile() if args.profile else None
    for i in range(args.repeat):
        if prof is not None and i == args.repeat - 1:
            prof.enable()
        c0, w0 = time.process_time(), time.perf_counter()
        s = steps.step_template(ctx, store, poses)
        c1, w1 = time.process_time(), time.perf_counter()
        if prof is not None:
            prof.disable()
        print(f"template step: {c1 - c0:.2f} s CPU, {w1 - w0:.2f} s wall, load average {os.getloadavg()[0]:.1f}; "
              f"placed {s['placed']} of {s['keypoints']}, time offset {s['time_offset_mocap_frames']:.4f} mo-cap frames",
              flush=True)
    if prof is not None:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
    return 0


if __name__ == "__main__":
    sys.exit(main())
