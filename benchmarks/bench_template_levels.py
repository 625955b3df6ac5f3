"""Template levels on real-sized clicks: how many keypoints are placed and how far from the truth.

    python benchmarks/bench_template_levels.py [--seeds 20] [--draws 4] [--seed-list 1,2,3] [--noise-px 1]
                                               [--click-seed session|N] [--body-prior on|off]
                                               [--body-frames synthetic|own]

For each seed (drawn at random unless ``--seed-list``; printed so a run can be
repeated) it runs the commands of issue 12 in a temporary folder:

    pop3d synth DS --birds 2 --seconds 4 --seed S --resolution 960x540 --no-video
    pop3d annotate-sim SEQ --frames 5 --noise-px 1 --seed C
    pop3d run SEQ

and compares ``Data/<bird>.template.json`` with ``GroundTruth/templates.json``.
``C`` is the session's seed S by default (``--click-seed session``): with one fixed
``C`` (the issue's ``--seed 3``) every session gets the same annotated frames and
the same click-noise draws, so its keypoints' errors are correlated across seeds.

Two denominators are printed. "Clicked in >= 2 views (over all annotated frames)":
clicked by at least two distinct cameras, in any frames (the issue's wording: a view
is a camera); and, as before, keypoints with at least two clicks (one camera in two
frames counts). Errors and the count over 10 mm are over every placed keypoint. The
expected count over 10 mm is the sum over placed keypoints of P(error > 10 mm) from
their covariances. ``--draws N`` repeats the whole set N times with fresh seeds and
prints one line per draw (targets: >= 90% placed, median <= 5 mm, none over 10 mm), with the
calibration of the placed keypoints' covariances (mean Mahalanobis^2 of the error, 3 when
calibrated; share inside the 90% region). ``--body-prior off`` solves without the body-plan prior.
``--body-frames own`` rewrites every bird's ``<bird>.mp`` before ``run``, each body about its markers'
centroid and turned at random (as ``pop3d assemble`` writes them, about each bird's own markers: the
synthetic frames are anatomical and alike across birds, these share no body plan), and compares the
templates with the truth moved the same way.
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

CHI2_3_90 = 6.251388631170325  # chi-square, 3 dof, 90% quantile


def own_frames(seq: Path, species, rng) -> dict:
    """Rewrite each bird's ``.mp`` with every body about its markers' centroid, turned at random; returns
    {bird: {body prefix: (Q (3, 3), c (3,))}}, the new body coordinates being ``Q (x - c)``."""
    from pop3d.geometry import rodrigues_to_matrix
    from pop3d.io.pipeline_files import read_marker_template, write_marker_template

    moves = {}
    for path in sorted((seq / "POP3DAP_Data" / "Data").glob("*.mp")):
        bird = path.stem
        tmpl = read_marker_template(path)
        moves[bird] = {}
        for body in species.bodies:
            names = [m for m in body.markers if m in tmpl]
            c = np.mean([tmpl[m] for m in names], axis=0)
            Q = rodrigues_to_matrix(rng.normal(0.0, 1.5, 3))
            moves[bird][body.prefix] = (Q, c)
            for m in names:
                tmpl[m] = Q @ (tmpl[m] - c)
        write_marker_template(path, bird, tmpl)
    return moves


def one_seed(seed: int, noise_px: float, root: Path, click_seed: int | None = None, frames: str = "synthetic") -> list[dict]:
    """Rows (bird, keypoint, clicks, status, uncertainty_mm, error_mm) of one session."""
    from pop3d.cli import main as cli
    from pop3d.io.dataset import read_sequence
    from pop3d.pipeline.steps import load_annotations, open_context

    ds = root / f"DS{seed}"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert cli(["synth", str(ds), "--birds", "2", "--seconds", "4", "--seed", str(seed),
                    "--resolution", "960x540", "--no-video", "--no-progress"]) == 0
        seq = next(ds.glob("*/Sequence*"))
        moves = (own_frames(seq, read_sequence(seq, tables="none").species, np.random.default_rng(seed))
                 if frames == "own" else {})
        assert cli(["annotate-sim", str(seq), "--frames", "5", "--noise-px", str(noise_px), "--seed",
                    str(seed if click_seed is None else click_seed)]) == 0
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
            err = m2 = np.nan
            if e["xyz_mm"] is not None:
                truth = np.asarray(gt[bird]["bodies"][kp.body][kp.name], float)
                if moves:
                    Q, c = moves[bird][kp.body]
                    truth = Q @ (truth - c)
                d = np.asarray(e["xyz_mm"]) - truth
                err = float(np.linalg.norm(d))
                m2 = float(d @ np.linalg.solve(np.asarray(e["cov_mm2"]), d))
            rows.append({"seed": seed, "bird": bird, "keypoint": kp.name, "clicks": int(clicks[b, k]), "cameras": int(cameras[b, k]),
                         "status": e["status"], "uncertainty_mm": e["uncertainty_mm"], "error_mm": err,
                         "p_beyond": e.get("p_beyond"), "tail_refused": e["reason"].startswith("P(error"),
                         "mahalanobis2": m2, "prior": "prior" in e})
    return rows


def summary(rows) -> dict:
    """Share placed (both denominators), median / largest error, count over 10 mm, expected count."""
    cams2 = [x for x in rows if x["cameras"] >= 2]
    clicks2 = [x for x in rows if x["clicks"] >= 2]
    placed = [x for x in rows if x["status"] != "refused"]
    err = np.array([x["error_mm"] for x in placed])
    return {"placed_cams": sum(x["status"] != "refused" for x in cams2) / max(len(cams2), 1),
            "n_cams": len(cams2), "placed_clicks": sum(x["status"] != "refused" for x in clicks2) / max(len(clicks2), 1),
            "n_clicks": len(clicks2), "n_placed": len(placed),
            "uncertain": sum(x["status"] == "uncertain" for x in placed),
            "median": float(np.median(err)) if len(err) else float("nan"),
            "max": float(err.max()) if len(err) else float("nan"), "over10": int((err > 10).sum()),
            "expected": float(sum(x["p_beyond"] or 0.0 for x in placed)),
            "tail_refused": sum(x["tail_refused"] for x in rows),
            "m2": float(np.nanmean([x["mahalanobis2"] for x in placed])) if placed else float("nan"),
            "in90": float(np.nanmean([x["mahalanobis2"] <= CHI2_3_90 for x in placed])) if placed else float("nan"),
            "with_prior": sum(x["prior"] for x in placed)}


def print_summary(label: str, s: dict) -> None:
    print(f"{label}: placed {100 * s['placed_cams']:.1f}% of {s['n_cams']} clicked by >= 2 cameras "
          f"({100 * s['placed_clicks']:.1f}% of {s['n_clicks']} with >= 2 clicks; {s['uncertain']} of "
          f"{s['n_placed']} placed uncertain), error median {s['median']:.2f} mm, max {s['max']:.2f} mm, "
          f"over 10 mm: {s['over10']}, expected over 10 mm {s['expected']:.2f}, tail-refused {s['tail_refused']}; "
          f"Mahalanobis^2 mean {s['m2']:.2f} (3), in the 90% region {100 * s['in90']:.1f}%, "
          f"with the body-plan prior {s['with_prior']}",
          flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="number of random seeds per draw (default 20)")
    ap.add_argument("--draws", type=int, default=1, help="independent sets of --seeds seeds (default 1)")
    ap.add_argument("--seed-list", default=None, help="comma-separated seeds instead of random ones (one draw)")
    ap.add_argument("--noise-px", type=float, default=1.0)
    ap.add_argument("--click-seed", default="session",
                    help="annotate-sim --seed: 'session' (the session's seed, default) or a fixed number (the issue: 3)")
    ap.add_argument("--body-prior", choices=("on", "off"), default="on",
                    help="the body-plan prior of the templates (pop3d.pipeline.template_prior; default on, as pop3d)")
    ap.add_argument("--body-frames", choices=("synthetic", "own"), default="synthetic",
                    help="the .mp frames: as synthesised (anatomical, alike across birds) or each bird's own")
    ap.add_argument("--verbose", action="store_true", help="one line per seed")
    ap.add_argument("--rows", default=None, help="write every keypoint's row (JSON lines) to this file")
    args = ap.parse_args(argv)
    click = None if args.click_seed == "session" else int(args.click_seed)
    from pop3d.pipeline import template  # the default solve_templates reads (pop3d.pipeline.template_prior)

    template.BODY_PLAN_PRIOR = args.body_prior == "on"
    rng = np.random.default_rng()
    draws = ([[int(s) for s in args.seed_list.split(",")]] if args.seed_list else
             np.split(rng.choice(100_000, args.seeds * args.draws, replace=False), args.draws))
    t0, totals = time.perf_counter(), []
    for d, seeds in enumerate(draws):
        seeds = [int(s) for s in seeds]
        print(f"draw {d + 1}: seeds {','.join(map(str, seeds))}  (click seed {args.click_seed}, "
              f"load average {os.getloadavg()[0]:.1f})", flush=True)
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for s in seeds:
                r = one_seed(s, args.noise_px, Path(tmp), click, args.body_frames)
                rows += r
                if args.rows:
                    with open(args.rows, "a") as fh:
                        fh.writelines(json.dumps(x) + "\n" for x in r)
                if args.verbose:
                    print_summary(f"  seed {s:6d}", summary(r))
        totals += rows
        print_summary(f"draw {d + 1} ({len(seeds)} seeds)", summary(rows))
    if len(draws) > 1:
        print_summary(f"all {len(draws)} draws", summary(totals))
    print(f"{time.perf_counter() - t0:.0f} s, load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
