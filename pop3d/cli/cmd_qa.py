"""QA commands: ``pop3d qa``, ``pop3d gaps``, ``pop3d gapfill-eval``, ``pop3d pose-variation``."""

from __future__ import annotations

import sys
from pathlib import Path

from ..progress import progress_bar as tqdm  # only on a terminal
from . import print_json

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("qa", help="flag bad annotations (detector GESD, mo-cap residuals, gaps)",
                       description="Compare detector predictions with the propagated keypoints "
                                   "(GESD per keypoint, cameras combined by agreement), add "
                                   "detector-free flags from the mo-cap, and write "
                                   "QA/flags.csv, filtered Keypoint2DFiltered CSVs, a JSON "
                                   "report and PNG plots in the workspace. QA/verdicts.csv "
                                   "(the user's decisions) is never touched.")
    p.add_argument("sequence", type=Path, help="sequence folder")
    p.add_argument("--predictions", type=Path,
                   help="folder of per-camera files (*CamN*.csv/.h5: DLC, SLEAP, 3D-POP layout) or one file "
                        "(default: <sequence>/Predictions/ when present)")
    p.add_argument("--mapping", type=Path, help="YAML mapping of individuals/keypoints to birds/keypoints")
    p.add_argument("--camera", help="camera of a single prediction file without CamN in its name")
    p.add_argument("--workspace", type=Path, help="write here instead of <sequence>/POP3DAP_Data")
    p.add_argument("--points", choices=("auto", "workspace", "published"), default="auto",
                   help="the annotations to check: pop3d's propagation in the workspace, the "
                        "published Annotation/ files, or auto: the workspace's when `pop3d run` "
                        "has written them (default; export uses the same ones)")
    p.add_argument("--alpha", type=float, default=0.05, help="GESD significance (default 0.05)")
    p.add_argument("--max-outliers", type=float, default=0.2,
                   help="GESD maximum outlier fraction (default 0.2)")
    p.add_argument("--min-keypoints", type=int, default=2,
                   help="outlier keypoints for a body part to vote in a camera (default 2)")
    p.add_argument("--min-cameras", type=int, default=2, help="agreeing cameras to flag (default 2)")
    p.add_argument("--likelihood", type=float, default=0.5,
                   help="predictions below this likelihood are not tested (default 0.5)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run_qa_cmd)

    g = sub.add_parser("gaps", help="gap statistics of the mo-cap (1, 2-30, >30 frames)",
                       description="Count gaps (frames without a pose) per bird and body part.")
    g.add_argument("sequence", type=Path)
    g.add_argument("--json", action="store_true", help="print a JSON summary")
    g.set_defaults(func=run_gaps)

    e = sub.add_parser("gapfill-eval", help="the paper's gap-fill evaluation (RMSE mm per keypoint)",
                       description="Remove 25%% of the video frames' mo-cap in random gaps of 30-90 "
                                   "frames (seeded), fill them (linear, spline, hybrid = "
                                   "triangulated detector predictions) and print RMSE per keypoint.")
    e.add_argument("sequence", type=Path)
    e.add_argument("--predictions", type=Path, help="detector predictions (needed for hybrid)")
    e.add_argument("--mapping", type=Path)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--reference-gaps", action="store_true",
                   help="the released script's variant: 30%% in 31-frame gaps")
    e.add_argument("--likelihood", type=float, default=0.8,
                   help="predictions below this likelihood are not triangulated (default 0.8)")
    e.add_argument("--points", choices=("auto", "workspace", "published"), default="auto",
                   help="the mo-cap-derived points to remove and fill: pop3d's propagation in the "
                        "workspace (sub-frame sync), the published Annotation/ files, or auto: "
                        "the workspace's when `pop3d run` has written them (default)")
    e.add_argument("--workspace", type=Path, help="workspace folder (default <sequence>/POP3DAP_Data)")
    e.add_argument("--against", choices=("mocap", "truth"), default="mocap",
                   help="compare with the mo-cap (the paper) or, for a synthetic sequence, "
                        "the true points in GroundTruth/")
    e.add_argument("--json", action="store_true", help="print a JSON summary")
    e.set_defaults(func=run_gapfill_eval)

    v = sub.add_parser("pose-variation", help="head/body plane orientations and unique poses",
                       description="Head plane (beak, eyes) and body plane (tail, shoulders): "
                                   "angles of the normals to the world axes, histograms and the "
                                   "number of unique orientations at 1-degree bins.")
    v.add_argument("sequence", type=Path)
    v.add_argument("--bin", type=float, default=1.0, help="bin width, degrees (default 1)")
    v.add_argument("--json", action="store_true", help="print a JSON summary")
    v.set_defaults(func=run_pose_variation)


def _predictions(seq, path, mapping, camera=None):
    from ..qa.predictions import load_predictions  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`

    return load_predictions(path, seq.camera_names, seq.birds, seq.species.keypoint_names,
                            seq.n_frames, mapping=mapping, camera=camera)


def run_qa_cmd(args) -> int:
    from ..qa.flags import FlagConfig  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`
    from ..qa.heap import one_malloc_arena
    from ..qa.step import qa_steps  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`

    one_malloc_arena()  # this process runs one QA: its threads share what they free
    cfg = FlagConfig(alpha=args.alpha, max_outlier_fraction=args.max_outliers,
                     min_keypoints=args.min_keypoints, min_cameras=args.min_cameras,
                     likelihood_threshold=args.likelihood)
    bar = tqdm(total=100, desc="qa", file=sys.stderr, disable=args.json or None)
    gen = qa_steps(args.sequence, args.workspace, predictions=args.predictions or "auto",
                   mapping=args.mapping, camera=args.camera, points=args.points, cfg=cfg,
                   plots=not args.no_plots)
    while True:
        try:
            frac, _ = next(gen)
            bar.update(round(100 * frac) - bar.n)
        except StopIteration as stop:
            outcome = stop.value
            break
    bar.close()
    result, files, summary = outcome.result, outcome.files, outcome.summary()
    if args.json:
        print_json(summary)
    else:
        print(f"{outcome.sequence.name} ({outcome.points} points): {len(result.flags)} flag rows; "
              f"{summary['filtered_percent']}% of (frame, bird, body part) filtered")
        for reason, n in summary["flags_by_reason"].items():
            print(f"  {reason:<16}{n:>8}")
        for p in result.problems:
            print(f"  note: {p}")
        print(f"  written: {files['flags']}")
    return 0


def run_gaps(args) -> int:
    from ..io.dataset import read_sequence  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`
    from ..qa.gaps import gap_statistics  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`

    seq = read_sequence(args.sequence)
    stats = gap_statistics(seq.points3d, seq.species, seq.birds)
    if args.json:
        print_json({"sequence": seq.name, "frames": seq.n_frames, "rows": stats.rows()})
    else:
        print(f"{seq.name}: {seq.n_frames} frames")
        print(stats.table())
    return 0


def run_gapfill_eval(args) -> int:
    from ..io.dataset import read_sequence  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`
    from ..qa.gapfill_eval import METHODS, evaluate_gapfill  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`

    seq = read_sequence(args.sequence)
    points, source = _gapfill_points(seq, args.points, args.workspace)
    pred = _predictions(seq, args.predictions, args.mapping) if args.predictions else None
    methods = METHODS if pred is not None else ("linear", "spline")
    reference = None
    if args.against == "truth":
        from ..qa.accuracy import true_points3d  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`

        reference = true_points3d(seq)
    res = evaluate_gapfill(points, seq.species, pred, seq.cameras, seed=args.seed,
                           mode="reference" if args.reference_gaps else "paper", methods=methods,
                           likelihood_threshold=args.likelihood, reference=reference,
                           progress=not args.json)
    if args.json:
        out = res.as_dict()
        out["sequence"] = seq.name
        out["against"] = args.against
        out["points"] = source
        print_json(out)
    else:
        print(f"{seq.name}: {100 * res.removed_fraction:.1f}% of (frame, bird) removed from the "
              f"{source} points; RMSE mm against the {args.against}")
        print(res.table())
        if pred is None:
            print("(no --predictions: hybrid skipped)")
    return 0


def _with_points(seq, choice: str, workspace):
    """The sequence with the chosen annotations (see ``--points``) and their source name."""
    from ..qa.step import choose_points  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`
    from ..workspace import Workspace  # psygnal: deferred, +0.07 s on `pop3d --help`

    return choose_points(seq, choice, Workspace(seq.path, workspace))


def _gapfill_points(seq, choice: str, workspace):
    """(points3d, source name) for gapfill-eval."""
    seq, source = _with_points(seq, choice, workspace)
    return seq.points3d, source


def run_pose_variation(args) -> int:
    from ..io.dataset import read_sequence  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`
    from ..qa.posevar import pose_variation  # scipy.stats, pandas: deferred, +1.3 s on `pop3d --help`

    seq = read_sequence(args.sequence)
    res = pose_variation(seq.points3d, seq.species, bin_deg=args.bin)
    if args.json:
        print_json({"sequence": seq.name, "bin_deg": args.bin,
                    "planes": {k: v.summary() for k, v in res.items()}})
    else:
        for name, pv in res.items():
            s = pv.summary()
            print(f"{name} plane: {pv.n_valid} (frame, bird) poses, "
                  f"{pv.unique_orientations} unique orientations at {args.bin:g} deg")
            for axis in "xyz":
                a = s[f"angle_{axis}_deg"]
                if a["mean"] is not None:
                    print(f"  angle to {axis}: mean {a['mean']:.1f}, sd {a['std']:.1f}, "
                          f"range {a['min']:.1f}-{a['max']:.1f} deg")
    return 0
