"""`pop3d export`: dataset subsets for training (COCO, DeepLabCut, YOLO, 3D-POP, N6000, 3D)."""

from __future__ import annotations

import sys
from pathlib import Path

from pop3d.errors import Pop3dError

from ..errors import EmptyResultError
from ..export.records import CropSettings
from ..export.select import SelectOptions
from . import print_json

__all__ = ["register"]

_FORMATS = ("coco", "dlc", "yolo", "yolo-pose", "3dpop", "n6000", "lift3d")


def register(subparsers) -> None:
    """Add the ``export`` sub-command."""
    p = subparsers.add_parser(
        "export", help="export a subset of annotated sequences for training",
        description="Export the keypoints of SEQUENCE_OR_ROOT (one sequence folder, or a dataset "
                    "root: every sequence in it) as a training set: COCO keypoints, a DeepLabCut "
                    "project, YOLO / YOLO-pose, 3D-POP layout CSVs, N6000-style JSON or per-frame "
                    "3D for lifting. Keypoints come from the workspace's propagated results when "
                    "present, else the published Annotation/ files. Images are cut frame-exactly "
                    "from the videos; an interrupted export continues when rerun. See "
                    "docs/export.md.")
    p.add_argument("source", type=Path, metavar="SEQUENCE_OR_ROOT")
    p.add_argument("--format", required=True, choices=_FORMATS)
    p.add_argument("--out", type=Path, help="export folder (required unless --dry-run)")
    p.add_argument("--dry-run", action="store_true", help="only print counts per split")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--workspace", type=Path, help="workspace of the sequence "
                   "(default <sequence>/POP3DAP_Data)")
    g = p.add_argument_group("selection")
    g.add_argument("--sequences", help="comma-separated trial names or numbers (default all)")
    g.add_argument("--filtered", action="store_true",
                   help="use the published Keypoint2DFiltered 2D (GESD-filtered)")
    g.add_argument("--cameras", help="comma-separated camera names (default all)")
    g.add_argument("--birds", help="comma-separated bird IDs (default all)")
    g.add_argument("--frames", help="video frame range START:STOP (STOP excluded)")
    g.add_argument("--every", type=int, default=1, help="keep every N-th frame (default 1)")
    s = g.add_mutually_exclusive_group()
    s.add_argument("--random", type=int, metavar="K", help="K random frames per sequence")
    s.add_argument("--stratified", type=int, metavar="K",
                   help="K frames per sequence spread over pose variation")
    g.add_argument("--seed", type=int, default=0, help="seed of sampling and splits (default 0)")
    g.add_argument("--max-overlap", type=float, default=0.3,
                   help="drop birds whose box is covered by another's by more than this fraction "
                        "(default 0.3, as the paper; negative = keep all)")
    g.add_argument("--keep-partial", action="store_true",
                   help="keep birds partly outside the image")
    g.add_argument("--keep-gaps", action="store_true", help="keep frames with mo-cap gaps")
    g.add_argument("--keep-flagged", action="store_true", help="keep frames flagged in QA")
    g.add_argument("--keep-rejected", action="store_true", help="keep rejected QA verdicts")
    g.add_argument("--exclude-uncertain", action="store_true",
                   help="export keypoints marked uncertain in <workspace>/Data/<trial>."
                        "template_status.csv as not labelled (v=0, no 3D)")
    g.add_argument("--drop-occluded", action="store_true",
                   help="export occluded keypoints as not labelled (v=0)")
    g.add_argument("--min-keypoints", type=int, default=1,
                   help="labelled keypoints a bird needs in a view (default 1)")
    g.add_argument("--box-margin", type=float, default=0.1,
                   help="box margin, fraction of the box's larger side (default 0.1)")
    t = p.add_argument_group("splits")
    t.add_argument("--split", choices=("none", "sequence", "bird", "frame"), default="none",
                   help="split train/val/test by sequence, bird or blocks of frames")
    t.add_argument("--fractions", default="0.6,0.3,0.1",
                   help="train,val,test shares (default 0.6,0.3,0.1)")
    t.add_argument("--split-block", type=int, default=300,
                   help="frames per block with --split frame (default 300)")
    i = p.add_argument_group("images")
    i.add_argument("--crop", action="store_true", help="one crop per bird instead of full frames")
    i.add_argument("--crop-size", type=int, default=256, help="crop output side px (default 256; "
                   "0 = source resolution)")
    i.add_argument("--crop-margin", type=float, default=0.25,
                   help="crop margin, fraction of the box's larger side (default 0.25)")
    i.add_argument("--image-format", choices=("jpg", "png"), default=None,
                   help="default: png for dlc, jpg otherwise")
    i.add_argument("--quality", type=int, default=95, help="JPEG quality (default 95)")
    i.add_argument("--no-images", action="store_true", help="write labels only")
    i.add_argument("--jobs", type=int, default=2, help="videos decoded at once (default 2)")
    i.add_argument("--scorer", default="pop3d", help="DeepLabCut scorer name")
    i.add_argument("--rescale-to-video", action="store_true",
                   help="when a video's size differs from its calibration's, scale the "
                        "keypoints to the video (default: refuse)")
    i.add_argument("--n6000-nulls", action="store_true",
                   help="n6000: write missing keypoints as null (default: left out, as the "
                        "official ImageReader needs)")
    p.set_defaults(func=run_export_cmd)


def _names(text):
    return tuple(x.strip() for x in text.split(",") if x.strip()) if text else None


def _frames(text):
    if not text:
        return None
    try:
        a, b = text.split(":")
        return (int(a) if a else 0, int(b) if b else 2**62)
    except ValueError:
        raise Pop3dError(f"--frames: expected START:STOP, got {text!r}") from None


def _fractions(text) -> dict:
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise Pop3dError(f"--fractions: expected three numbers, got {text!r}") from None
    if len(v) != 3 or min(v) < 0 or sum(v) <= 0:
        raise Pop3dError(f"--fractions: expected three non-negative shares, got {text!r}")
    return dict(zip(("train", "val", "test"), v))


def options_from_args(args):
    """ExportOptions from parsed arguments."""
    from ..export.images import ImageSettings  # cv2: deferred, +0.1 s on `pop3d --help`
    from ..export.run import ExportOptions  # cv2, pandas: deferred, +0.6 s on `pop3d --help`

    for name in ("every", "jobs", "split_block", "min_keypoints"):
        if getattr(args, name) < 1:
            raise Pop3dError(f"--{name.replace('_', '-')}: must be >= 1")
    sel = SelectOptions(
        cameras=_names(args.cameras), birds=_names(args.birds), frame_range=_frames(args.frames),
        every=args.every, n_random=args.random, n_stratified=args.stratified, seed=args.seed,
        crop=args.crop, exclude_flagged=not args.keep_flagged,
        exclude_rejected=not args.keep_rejected, exclude_gaps=not args.keep_gaps,
        exclude_partial=not args.keep_partial,
        max_overlap=None if args.max_overlap < 0 else args.max_overlap,
        include_occluded=not args.drop_occluded, min_keypoints=args.min_keypoints,
        box_margin=args.box_margin, split_by=None if args.split == "none" else args.split,
        split_fractions=_fractions(args.fractions), split_block=args.split_block,
        exclude_uncertain=args.exclude_uncertain)
    images = None if args.no_images else ImageSettings(args.image_format or "", args.quality,
                                                       args.jobs)
    return ExportOptions(args.format, args.out, sel,
                         CropSettings(args.crop_margin, args.crop_size or None), images,
                         args.scorer, rescale=args.rescale_to_video,
                         n6000_nulls=args.n6000_nulls)


def run_export_cmd(args) -> int:
    """Run one export; exit code 0, 4 when nothing would be exported (with the reason)."""
    from ..export.loading import load_sources  # psygnal via pop3d.workspace: deferred, +0.07 s on `pop3d --help`
    from ..export.run import run_export  # cv2, pandas: deferred, +0.6 s on `pop3d --help`

    if args.out is None and not args.dry_run:
        raise Pop3dError("--out is required (or use --dry-run)")
    opt = options_from_args(args)
    sources = load_sources(args.source, workspace=args.workspace,
                           sequences=_names(args.sequences), filtered=args.filtered,
                           keep_sequence=args.format == "3dpop")
    try:
        summary = run_export(sources, opt, dry_run=args.dry_run, progress=not args.json)
    except EmptyResultError as exc:
        partial = getattr(exc, "summary", None)
        if args.json and partial:
            print_json(partial)
        raise
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    if summary["explain"]["empty"]:
        raise EmptyResultError(f"nothing to export: {summary['explain']['empty']}")
    return 0


def _print_summary(s: dict) -> None:
    out = sys.stdout
    for split, c in s["counts"].items():
        print(f"{split:>6}: {c['images']} images, {c['instances']} bird instances, "
              f"{c['sequences']} sequences, {c['birds']} birds", file=out)
    ex = {k: v for k, v in s["excluded"].items() if v}
    why = s["explain"]
    fun = why["funnel"]
    if fun["too_few_keypoints"]:
        ex = {"too_few_keypoints": fun["too_few_keypoints"], **ex}
    if fun["sampled_out"]:
        ex["sampled_out"] = fun["sampled_out"]
    if ex:
        print(f"excluded {why['unit']}: " + ", ".join(f"{k} {v}" for k, v in ex.items()),
              file=out)
    for name, k in why["keypoints"].items():
        if k["placed"] < k["total"] or k["uncertain"]:
            unc = f", {k['uncertain']} uncertain" + (" (dropped)" if k["uncertain_dropped"]
                                                     else "") if k["uncertain"] else ""
            print(f"{name}: {k['placed']} of {k['total']} keypoints placed{unc}", file=out)
    for name, birds in why["birds"].items():
        zero = [b for b, n in birds.items() if n == 0]
        if zero and len(zero) < len(birds):
            print(f"{name}: no instance of bird(s) {', '.join(zero)}", file=out)
        elif zero and len(why["birds"]) > 1 and not why["empty"]:
            print(f"{name}: nothing exported from this sequence", file=out)
    for note in why["splits"]["notes"] + s.get("rescaled", []):
        print(f"note: {note}", file=out)
    leak = s["leakage"]
    for key in ("sequences", "birds", "individuals", "recordings"):
        for pair, names in leak[key].items():
            shown = ", ".join(names[:5]) + (" ..." if len(names) > 5 else "")
            print(f"leakage: splits {pair.replace('|', ' and ')} share {len(names)} {key}: "
                  f"{shown}", file=out)
    if not s.get("dry_run"):
        img = s.get("images") or {}
        if img:
            print(f"images: {img['written']} written, {img['skipped']} already done", file=out)
        print(f"wrote {s['out']}", file=out)
