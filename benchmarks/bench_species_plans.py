"""Accuracy of the method for body plans other than the pigeon (README figures table).

    python benchmarks/bench_species_plans.py [PLAN.toml ...] [--seeds 5] [--birds 2] [--seconds 10]
        [--frames 8] [--noise-px 0.5] [--jitter 0.3]

Default plans: resources/species/songbird.toml (2 bodies x 3 markers, 7 keypoints)
and resources/species/one-body.toml (1 body x 4 markers, 6 keypoints). For each plan
and seed 1..N it runs, in a temporary folder,

    pop3d synth DS --birds B --seconds S --seed N --resolution 960x540 --no-video --species PLAN --jitter J
    pop3d annotate-sim SEQ --frames FR --noise-px SIGMA --seed 3
    pop3d run SEQ
    pop3d validate SEQ --json

and prints per plan: keypoints placed (good / uncertain), the propagated 3D and 2D
RMSE on fault-free frames (mean and worst seed; budget 3D <= 3 mm) and the largest
template error.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args):
    from pop3d.cli import main as cli

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        rc = cli([str(a) for a in args])
    return rc, out.getvalue()


def one(plan: Path, seed: int, args, tmp: Path) -> dict:
    ds = tmp / f"{plan.stem}{seed}"
    assert _cli("synth", ds, "--birds", args.birds, "--seconds", args.seconds, "--seed", seed, "--resolution",
                "960x540", "--no-video", "--no-progress", "--species", plan, "--jitter", args.jitter)[0] == 0
    seq = next(ds.glob("*/Sequence*"))
    assert _cli("annotate-sim", seq, "--frames", args.frames, "--noise-px", args.noise_px, "--seed", 3)[0] == 0
    rc, _ = _cli("run", seq)
    if rc != 0:
        return {"rc": rc}
    return json.loads(_cli("validate", seq, "--json")[1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("plans", nargs="*", type=Path,
                    default=[ROOT / "resources/species/songbird.toml", ROOT / "resources/species/one-body.toml"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--birds", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--noise-px", type=float, default=0.5)
    ap.add_argument("--jitter", type=float, default=0.3)
    args = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f}; {args.birds} birds, {args.seconds:g} s, 960x540, "
          f"{args.frames} frames clicked at {args.noise_px} px, jitter {args.jitter} mm, seeds 1..{args.seeds}")
    with tempfile.TemporaryDirectory() as tmp:
        for plan in args.plans:
            t0 = time.perf_counter()
            res = [one(plan, s, args, Path(tmp)) for s in range(1, args.seeds + 1)]
            ok = [r for r in res if "template" in r]
            e3 = np.array([r["propagation"]["rmse_3d_mm_clean"] for r in ok], float)
            e2 = np.array([r["propagation"]["rmse_2d_px_clean"] for r in ok], float)
            t = [r["template"] for r in ok]
            print(f"{plan.name}: {len(ok)}/{len(res)} runs exit 0; placed {sum(x['placed'] for x in t)}/"
                  f"{sum(x['keypoints'] for x in t)} ({sum(x['uncertain'] for x in t)} uncertain); "
                  f"3D RMSE {np.nanmean(e3):.2f} mm (worst seed {np.nanmax(e3):.2f}); "
                  f"2D {np.nanmean(e2):.2f} px (worst {np.nanmax(e2):.2f}); largest template error "
                  f"{max(x['error_mm_max'] or 0 for x in t):.2f} mm  [{time.perf_counter() - t0:.0f} s]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
