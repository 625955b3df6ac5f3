"""Template levels on real-sized clicks: how many keypoints are placed and how far from the truth.

    python benchmarks/bench_template_levels.py [--seeds 20] [--seed-list 1,2,3] [--noise-px 1]

For each seed (drawn at random unless ``--seed-list``; printed so a run can be
repeated) it runs the commands of issue 12 in a temporary folder:

    pop3d synth DS --birds 2 --seconds 4 --seed S --resolution 960x540 --no-video
    pop3d annotate-sim SEQ --frames 5 --noise-px 1 --seed 3
    pop3d run SEQ

and compares ``Data/<bird>.template.json`` with ``GroundTruth/templates.json``.
A keypoint counts as "clicked in >= 2 views" when it has at least two clicks over
all annotated frames and cameras (the share is also printed for keypoints clicked
by at least two distinct cameras: one camera in several frames rarely fixes a point). Printed: per seed the share placed (good or
uncertain) and the largest error; over all seeds the share placed, the median
and largest error, and how many are over 10 mm (targets: >= 90%, <= 5 mm, none).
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


def one_seed(seed: int, noise_px: float, root: Path) -> list[dict]:
    """Rows (bird, keypoint, clicks, status, uncertainty_mm, error_mm) of one session."""
    from pop3d.cli import main as cli
    from pop3d.pipeline.steps import load_annotations, open_context

    ds = root / f"DS{seed}"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert cli(["synth", str(ds), "--birds", "2", "--seconds", "4", "--seed", str(seed),
                    "--resolution", "960x540", "--no-video", "--no-progress"]) == 0
        seq = next(ds.glob("*/Sequence*"))
        assert cli(["annotate-sim", str(seq), "--frames", "5", "--noise-px", str(noise_px), "--seed", "3"]) == 0
        rc = cli(["run", str(seq)])
    assert rc in (0, 4), rc
    ctx = open_context(seq)
    _, xy, _ = load_annotations(ctx).arrays()
    clicks = np.isfinite(xy[..., 0]).sum((0, 1))  # (B, K)
    cameras = np.isfinite(xy[..., 0]).any(1).sum(0)  # (B, K) distinct cameras that clicked it
    gt = json.loads((seq / "GroundTruth" / "templates.json").read_text())
    rows = []
    for b, bird in enumerate(ctx.seq.birds):
        doc = ctx.ws.read_template_doc(bird)["keypoints"]
        for k, kp in enumerate(ctx.seq.species.keypoints):
            e = doc[kp.name]
            err = np.nan
            if e["xyz_mm"] is not None:
                err = float(np.linalg.norm(np.asarray(e["xyz_mm"]) - gt[bird]["bodies"][kp.body][kp.name]))
            rows.append({"seed": seed, "bird": bird, "keypoint": kp.name, "clicks": int(clicks[b, k]), "cameras": int(cameras[b, k]),
                         "status": e["status"], "uncertainty_mm": e["uncertainty_mm"], "error_mm": err,
                         "p_beyond": e.get("p_beyond"), "tail_refused": e["reason"].startswith("P(error")})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="number of random seeds (default 20)")
    ap.add_argument("--seed-list", default=None, help="comma-separated seeds instead of random ones")
    ap.add_argument("--noise-px", type=float, default=1.0)
    args = ap.parse_args(argv)
    seeds = ([int(s) for s in args.seed_list.split(",")] if args.seed_list else
             np.random.default_rng().choice(100_000, args.seeds, replace=False).tolist())
    print(f"seeds: {','.join(map(str, seeds))}  (load average {os.getloadavg()[0]:.1f})")
    rows, t0 = [], time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds:
            r = one_seed(s, args.noise_px, Path(tmp))
            rows += r
            el = [x for x in r if x["clicks"] >= 2]
            pl = [x for x in el if x["status"] != "refused"]
            worst = max((x["error_mm"] for x in pl), default=float("nan"))
            print(f"  seed {s:6d}: placed {len(pl)}/{len(el)} clicked in >= 2 views "
                  f"({sum(x['status'] == 'uncertain' for x in pl)} uncertain), largest error {worst:.2f} mm")
    el = [x for x in rows if x["clicks"] >= 2]
    pl = [x for x in el if x["status"] != "refused"]
    err = np.array([x["error_mm"] for x in pl])
    good = np.array([x["error_mm"] for x in pl if x["status"] == "good"])
    unc = np.array([x["error_mm"] for x in pl if x["status"] == "uncertain"])
    print(f"over {len(seeds)} seeds ({time.perf_counter() - t0:.0f} s): placed {len(pl)}/{len(el)} = "
          f"{100 * len(pl) / max(len(el), 1):.1f}% (target >= 90%), error median {np.median(err):.2f} mm "
          f"(target <= 5), max {err.max():.2f} mm, over 10 mm: {(err > 10).sum()} (target 0)")
    el2 = [x for x in el if x["cameras"] >= 2]
    print(f"  counting only keypoints clicked by >= 2 distinct cameras: placed "
          f"{sum(x['status'] != 'refused' for x in el2)}/{len(el2)} = "
          f"{100 * sum(x['status'] != 'refused' for x in el2) / max(len(el2), 1):.1f}%")
    tail = [x for x in el if x["tail_refused"]]
    expected = sum(x["p_beyond"] for x in pl if x["p_beyond"] is not None)
    print(f"  refused by the two-view tail rule (P(error > 10 mm) > 5%): {len(tail)}; expected number of "
          f"placed keypoints over 10 mm from their covariances: {expected:.2f}")
    print(f"  good: {len(good)} keypoints, error median {np.median(good):.2f} max {good.max():.2f} mm; "
          f"uncertain: {len(unc)}, median {np.median(unc) if len(unc) else float('nan'):.2f} "
          f"max {unc.max() if len(unc) else float('nan'):.2f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
