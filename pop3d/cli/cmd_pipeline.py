"""Pipeline commands: ``pop3d poses | triangulate | template | propagate | run | validate | annotate-sim``."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import EmptyResultError, Pop3dError
from ..progress import progress_bar as tqdm  # only on a terminal
from . import print_json

__all__ = ["register"]

_STEPS = ("poses", "triangulate", "template", "propagate")


def _common(p, json_help="print a JSON summary on stdout"):
    p.add_argument("sequence", type=Path, help="sequence folder (PigeonNN/SequenceS_nNN_DDMMYYYY)")
    p.add_argument("--workspace", type=Path, default=None,
                   help="folder to write into (default: <sequence>/POP3DAP_Data)")
    p.add_argument("--json", action="store_true", help=json_help)


def register(sub) -> None:
    p = sub.add_parser("poses", help="fit rigid-body poses to the mo-cap markers (Kabsch, 3+ markers)",
                       description="Fit each bird's marker template (<bird>.mp) to Raw3DTrackingData.csv in "
                                   "every mo-cap frame; writes Data/T.poses.npz with residuals.")
    _common(p)
    _poses_args(p)
    p.set_defaults(func=_run_step, step="poses")
    p = sub.add_parser("triangulate", help="triangulate the manual clicks (all views, robust)",
                       description="Triangulate every clicked keypoint from all views that see it; writes "
                                   "Data/T.triangulated.csv with per-view residuals and flags.")
    _common(p)
    p.set_defaults(func=_run_step, step="triangulate")
    p = sub.add_parser("template", help="solve each bird's keypoint template from all clicks",
                       description="One least-squares problem per keypoint over all annotated frames and views; "
                                   "writes Data/<bird>.customFeatures.txt and Data/<bird>.template.json.")
    _common(p)
    _template_args(p)
    p.set_defaults(func=_run_step, step="template")
    p = sub.add_parser("propagate", help="propagate templates to every video frame and camera",
                       description="3D, 2D (with distortion), visibility and boxes for every frame; writes "
                                   "Annotation/T-CamN-{Keypoint2D,Keypoint3D,BBox}.csv and T.propagation.npz "
                                   "in the workspace (never over the published files).")
    _common(p)
    _propagate_args(p)
    p.set_defaults(func=_run_step, step="propagate")
    p = sub.add_parser("run", help="poses, triangulate, template and propagate in order",
                       description="The whole annotation pipeline on one sequence.")
    _common(p)
    _propagate_args(p)
    _poses_args(p)
    _template_args(p)
    p.set_defaults(func=_run_all)
    p = sub.add_parser("validate", help="compare results with GroundTruth/ (synthetic sequences)",
                       description="Template error per keypoint and coverage, 2D/3D propagation error, "
                                   "pose errors vs an exact fit of the true template.")
    _common(p)
    p.set_defaults(func=_run_validate)
    p = sub.add_parser("annotate-sim", help="simulated clicks from ground truth (tests, demos)",
                       description="Clicks drawn from GroundTruth/ with Gaussian noise where each keypoint is "
                                   "truly visible; written as manual annotations (native + CamN_T.csv).")
    _common(p)
    p.add_argument("--frames", type=int, default=5, help="annotated frames (default 5)")
    p.add_argument("--noise-px", type=float, default=2.0, help="click noise sigma per axis, px (default 2)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(func=_run_sim)


def _poses_args(p):
    p.add_argument("--smooth", type=float, default=0.0, metavar="FRAMES",
                   help="Gaussian temporal smoothing of the poses, sigma in mo-cap frames (default 0: none)")


def _template_args(p):
    p.add_argument("--sigma-px", type=float, default=None, help="click noise in px (default: estimated)")
    p.add_argument("--time-offset", default="auto",
                   help="video/mo-cap offset in mo-cap frames: auto (estimate from the clicks), none, or a number")
    p.add_argument("--sync-model", choices=("auto", "line", "piecewise"), default="auto",
                   help="video->mo-cap map: one line through all flashes, or piecewise (default auto)")
    p.add_argument("--max-uncertainty", type=float, default=None, metavar="MM",
                   help="refuse level: do not place keypoints less certain than this (sqrt of the covariance "
                        "trace; default 6.93 mm, from the error budget in docs/pipeline.md); keypoints whose "
                        "error has a probability over 5%% of exceeding 10 mm (two views at a small angle) are "
                        "refused too")
    p.add_argument("--good-uncertainty", type=float, default=None, metavar="MM",
                   help="good level: placed keypoints less certain than this are marked uncertain "
                        "(default 3.46 mm, docs/pipeline.md)")
    p.add_argument("--no-body-prior", dest="body_prior", action="store_const", const=False, default=None,
                   help="solve each bird's keypoints from its own clicks only (default: the session's other "
                        "birds are a prior where their body frames share a body plan, docs/pipeline.md)")


def _propagate_args(p):
    p.add_argument("--templates", type=Path, default=None,
                   help="folder with <bird>.template.json / .customFeatures.txt of the same bird-day "
                        "(default: the workspace Data/)")
    p.add_argument("--clamp", action="store_true", help="clamp boxes to the image (not in the published data)")
    p.add_argument("--no-csv", action="store_true", help="write only the npz")
    p.add_argument("--offset", type=float, default=None, metavar="FRAMES",
                   help="video/mo-cap time offset in mo-cap frames (default: Data/T.timing.json from "
                        "`pop3d template`, else 0)")
    p.add_argument("--keep-suspect", action="store_true",
                   help="keep mo-cap fits with residual > 5x the body's median (default: drop them, NaN)")


def _ctx(args):
    from ..pipeline.steps import open_context  # pandas: deferred, +0.45 s on `pop3d --help`

    return open_context(Path(args.sequence).resolve(), args.workspace)


def _do(step, ctx, args, bar=None, cache=None):
    from ..pipeline import steps  # pandas: deferred, +0.45 s on `pop3d --help`

    cache = {} if cache is None else cache
    if step == "poses":
        cache["poses"] = steps.step_poses(ctx, args.smooth)
        return cache["poses"].summary()
    if step == "triangulate":
        cache.setdefault("store", steps.load_annotations(ctx))
        return steps.step_triangulate(ctx, cache["store"])
    if step == "template":
        cache.setdefault("store", steps.load_annotations(ctx))
        offset = args.time_offset if args.time_offset in ("auto", "none") else _number(args.time_offset)
        return steps.step_template(ctx, cache["store"], cache.get("poses"), args.sigma_px, offset, args.sync_model,
                                   args.max_uncertainty, args.good_uncertainty, args.body_prior)
    prog = (lambda cam: bar.set_postfix_str(f"wrote {cam}")) if bar is not None else None
    return steps.step_propagate(ctx, cache.get("poses"), args.templates, args.clamp, not args.no_csv, prog,
                                args.keep_suspect, args.offset)


def _number(text):
    try:
        return float(text)
    except ValueError:
        raise Pop3dError(f"--time-offset must be auto, none or a number of mo-cap frames, got {text!r}") from None


def _report(step, summary):
    probs = summary.get("problems") or []
    line = {"poses": lambda s: f"{s['frames']} mo-cap frames, {100 * s['valid_fraction']:.1f}% of body poses "
                               f"valid, residual median {s['residual_mm_median']} mm",
            "triangulate": lambda s: f"{s['triangulated']}/{s['points']} clicked points triangulated",
            "template": lambda s: f"{s['placed']}/{s['keypoints']} keypoints placed, "
                                  f"click noise {s['sigma_click_px']:.2f} px (levels: good <= "
                                  f"{s['levels']['good_mm']:.2f} mm, refused > {s['levels']['refuse_mm']:.2f} mm)",
            "propagate": lambda s: f"{s['frames']} frames x {s['birds']} birds x {s['cameras']} cameras, "
                                   f"{len(s['files'])} files"}[step]
    print(f"{step}: {line(summary)}")
    for bird, st in (summary.get("per_bird") or {}).items():
        print(f"  {bird}: {_bird_line(st) if step == 'template' else _propagated_line(st)}")
    for msg in probs[:20]:
        print(f"  warning: {msg}")
    if len(probs) > 20:
        print(f"  ... {len(probs) - 20} more (see --json)")


def _bird_line(st) -> str:
    """One bird's template outcome: placed (good, uncertain), refused with reasons, not clicked."""
    if st["placed"] + st["refused"] == 0:
        return f"not annotated ({st['not_clicked']} keypoints not clicked)"
    refused = [f"{k} ({v['reason']})" for k, v in st["keypoints"].items()
               if v["status"] == "refused" and v["reason"] != "not clicked"]
    uncertain = [k for k, v in st["keypoints"].items() if v["status"] == "uncertain"]
    text = f"{st['placed']} placed ({st['good']} good, {st['uncertain']} uncertain"
    text += f": {', '.join(uncertain)})" if uncertain else ")"
    if refused:
        text += f"; {len(refused)} refused: " + "; ".join(refused)
    if st["not_clicked"]:
        text += f"; {st['not_clicked']} not clicked"
    return text


def _propagated_line(st) -> str:
    return (f"{st['keypoints_with_template']} keypoint templates, keypoints in {st['frames_with_a_keypoint']} "
            f"frames ({st['keypoint_frames']} keypoint-frames)")


def _empty(summary) -> None:
    """Exit 4 (the step ran, its result is unusable) with the step's reason."""
    if summary.get("empty"):
        raise EmptyResultError(summary["empty"])


def _run_step(args) -> int:
    ctx = _ctx(args)
    with tqdm(total=1, desc=args.step, file=sys.stderr, disable=None) as bar:
        summary = _do(args.step, ctx, args, bar)
        bar.update()
    print_json(summary) if args.json else _report(args.step, summary)
    _empty(summary)
    return 0


def _run_all(args) -> int:
    ctx = _ctx(args)
    out: dict = {}
    cache: dict = {}
    with tqdm(_STEPS, desc="pipeline", file=sys.stderr, disable=None) as bar:
        for step in bar:
            bar.set_description(step)
            out[step] = _do(step, ctx, args, bar, cache)
            if out[step].get("empty"):
                break  # nothing to propagate: say why (exit 4) instead of writing all-NaN tables
    if args.json:
        print_json(out)
    else:
        for step in out:
            _report(step, out[step])
    for summary in out.values():
        _empty(summary)
    return 0


def _run_validate(args) -> int:
    from ..pipeline.validate import validate  # pandas: deferred, +0.45 s on `pop3d --help`

    res = validate(_ctx(args))
    if args.json:
        print_json(res)
        return 0
    t, p = res["template"], res.get("propagation", {})
    print(f"{res['sequence']}: template RMSE max {t['rmse_mm_max']} mm, coverage90 {t['coverage90']}; "
          f"{t['placed']}/{t['keypoints']} placed ({t['good']} good, {t['uncertain']} uncertain), "
          f"error median {t['error_mm_median']} mm, max {t['error_mm_max']} mm")
    if "rmse_2d_px_clean" in p:
        print(f"  propagation: 2D {p['rmse_2d_px_clean']} px, 3D {p['rmse_3d_mm_clean']} mm (fault-free frames)")
    print(f"  poses: worst ratio vs exact fit {res['poses']['worst_ratio']}")
    return 0


def _run_sim(args) -> int:
    from ..pipeline.simulate import annotate_sim  # pandas: deferred, +0.45 s on `pop3d --help`

    res = annotate_sim(_ctx(args), args.frames, args.noise_px, args.seed)
    if args.json:
        print_json(res)
    else:
        print(f"annotate-sim: {res['clicks']} clicks ({res['not_visible']} not visible) on frames {res['frames']}")
    return 0
