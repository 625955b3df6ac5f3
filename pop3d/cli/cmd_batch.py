"""``pop3d batch ROOT --steps ...``: run steps over every sequence of a dataset root on Dask."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from ..batch.cluster import check_workers, open_cluster
from ..batch.plan import parse_steps, plan_tasks
from ..errors import Pop3dError
from ..jsonsafe import dumps
from . import print_json
from .cmd_export import options_from_args
from .cmd_export import register as register_export

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser(
        "batch", help="run steps over every sequence of a dataset root (Dask; resumable)",
        description="Run STEPs (video-index, proxies, run, qa, gapfill, export) over every sequence of ROOT as "
                    "Dask distributed tasks: one per sequence x step (x camera for the video steps), the "
                    "steps of a sequence as task dependencies. export makes one combined export of ROOT in --out, as "
                    "`pop3d export ROOT` does, from per-sequence shards (splits assigned over the whole root "
                    "first) and a merge task. By default a private LocalCluster on this "
                    "machine; --scheduler uses an existing (trusted) cluster. Tasks whose inputs, "
                    "parameters and pop3d version are unchanged since they finished are skipped, so an "
                    "interrupted batch continues when rerun. A broken sequence fails only its own tasks. "
                    "Exit 0 when nothing failed, else 1 (a bug), 3 (environment), 2 (bad input) or 4 "
                    "(empty result), the worst first. See docs/batch.md.")
    p.add_argument("root", type=Path, help="dataset root (Pop3DMetadata.csv + PigeonNN/<trial>/) or one sequence")
    p.add_argument("--steps", required=True,
                   help="comma-separated, among video-index, proxies, run, qa, gapfill, export")
    c = p.add_argument_group("cluster")
    c.add_argument("--workers", type=int, default=None,
                   help="LocalCluster worker processes, one thread each (default: CPU count, at most 8)")
    c.add_argument("--memory-limit", default="auto",
                   help="per LocalCluster worker, e.g. 2GB (default auto: the machine's memory shared)")
    c.add_argument("--scheduler", metavar="ADDRESS",
                   help="use an existing Dask scheduler (tcp://host:8786 or tls://...; trusted clusters only)")
    p.add_argument("--workspace-root", type=Path, default=None,
                   help="write each sequence's workspace to DIR/<trial> (default <sequence>/POP3DAP_Data)")
    p.add_argument("--force", action="store_true", help="run every task even if it is up to date")
    s = p.add_argument_group("step options")
    s.add_argument("--predictions", default="Predictions",
                   help="detector predictions folder, relative to each sequence or absolute "
                        "(default Predictions; qa is skipped where it is empty)")
    s.add_argument("--time-offset", default="auto",
                   help="run: video/mo-cap offset in mo-cap frames: auto (estimate from the clicks), none, "
                        "or a number (as `pop3d run --time-offset`)")
    s.add_argument("--max-uncertainty", type=float, default=None, metavar="MM",
                   help="run: refuse level of the templates (as `pop3d run --max-uncertainty`; default 6.93 mm)")
    s.add_argument("--good-uncertainty", type=float, default=None, metavar="MM",
                   help="run: good level of the templates (as `pop3d run --good-uncertainty`; default 3.46 mm)")
    s.add_argument("--proxy-width", type=int, default=960, help="proxies: width in px (default 960)")
    s.add_argument("--qa-plots", action="store_true", help="qa: also write the PNG plots")
    s.add_argument("--seed", type=int, default=0, help="gapfill: seed of the removed gaps (default 0)")
    s.add_argument("--format", choices=("coco", "dlc", "yolo", "yolo-pose", "3dpop", "n6000", "lift3d"),
                   help="export: format of the combined export (as `pop3d export --format`)")
    s.add_argument("--out", type=Path, help="export: the export folder (shards in OUT/.shards/<trial>)")
    s.add_argument("--export-options", default="", metavar="'OPTIONS'",
                   help="export: more `pop3d export` options in one quoted string, written with '=', e.g. "
                        "--export-options='--split sequence --fractions 0.7,0.3,0 --crop --every 5'")
    p.add_argument("--json", action="store_true",
                   help='print {"scheduler": ..., "tasks": [{"sequence", "step", "camera", "status", "error", ...}]}')
    p.add_argument("--events", action="store_true",
                   help='print one JSON object a line as the batch goes: {"event": "planned", "tasks": [...]}, '
                        '{"event": "scheduler", ...}, {"event": "task", ...status record} per finished task, '
                        '{"event": "finished", "exit_code": N} (for the app and other front ends)')
    p.set_defaults(func=run_batch_cmd)


def _params(args) -> dict:
    if args.proxy_width < 16 or args.proxy_width % 2:
        raise Pop3dError(f"--proxy-width: must be an even number >= 16, got {args.proxy_width}")
    offset = args.time_offset
    if offset not in ("auto", "none"):
        try:
            offset = float(offset)
        except ValueError:
            raise Pop3dError(f"--time-offset must be auto, none or a number of mo-cap frames, got {offset!r}") from None
    out = {"proxies": {"width": args.proxy_width, "threads": 1}, "run": {"time_offset": offset, "max_uncertainty": args.max_uncertainty,
                                                                 "good_uncertainty": args.good_uncertainty},
           "qa": {"predictions": args.predictions, "plots": bool(args.qa_plots)},
           "gapfill": {"predictions": args.predictions, "seed": args.seed}}

    if "export" in parse_steps(args.steps):
        from ..export.shards import options_to_dict  # cv2, yaml: deferred, only with export

        out["export"] = {"options": options_to_dict(_export_options(args))}
    return out


class _RaisingParser(argparse.ArgumentParser):
    def error(self, message):
        raise Pop3dError(f"--export-options: {message}")


def _export_options(args):
    """ExportOptions from --format, --out and --export-options (parsed by `pop3d export`'s own parser)."""
    if args.format is None or args.out is None:
        raise Pop3dError("--steps export needs --format and --out")
    parser = _RaisingParser(prog="pop3d batch")
    register_export(parser.add_subparsers(parser_class=_RaisingParser))
    try:
        extra = shlex.split(args.export_options or "")
    except ValueError as exc:
        raise Pop3dError(f"--export-options: {exc}") from None
    ns = parser.parse_args(["export", str(args.root), "--format", args.format, "--out",
                            str(args.out.resolve()), *extra])
    for name in ("sequences", "workspace", "dry_run", "filtered", "json"):
        if getattr(ns, name):
            raise Pop3dError(f"--export-options: --{name.replace('_', '-')} is not available in a batch "
                             "(the batch exports every sequence of ROOT)")
    return options_from_args(ns)


def run_batch_cmd(args) -> int:
    from ..batch.runner import batch_exit_code, run_batch  # psygnal via pop3d.workspace: deferred, +0.07 s on `pop3d --help`

    steps = parse_steps(args.steps)
    tasks = plan_tasks(args.root, steps, _params(args), args.workspace_root)
    if not tasks:
        raise Pop3dError(f"{args.root}: nothing to do (no sequences)")
    emit = _event if args.events else None
    if emit:
        emit({"event": "planned", "tasks": [{k: t[k] for k in ("key", "sequence", "step", "camera")}
                                            for t in tasks]})
    workers = args.workers if args.workers is not None else min(os.cpu_count() or 1, 8)
    with open_cluster(args.scheduler, workers, args.memory_limit) as cluster:
        n = check_workers(cluster, args.root)
        if not args.json:
            print(f"scheduler: {cluster.description}, {n} worker(s)", file=sys.stderr)
        if cluster.dashboard:
            print(f"dashboard: {cluster.dashboard}", file=sys.stderr)
        if emit:
            emit({"event": "scheduler", "scheduler": cluster.description, "workers": n,
                  "dashboard": cluster.dashboard})
        results = run_batch(cluster.client, tasks, force=args.force, progress=not (args.json or args.events),
                            on_result=(lambda r: emit({"event": "task", **r})) if emit else None)
    code = batch_exit_code(results)
    if emit:
        emit({"event": "finished", "exit_code": code,
              "counts": {s: sum(r["status"] == s for r in results) for s in ("done", "skipped", "failed")}})
    if args.json:
        print_json({"scheduler": cluster.description, "tasks": results, "exit_code": code})
    else:
        _print_summary(results)
    return code


def _event(obj: dict) -> None:
    """One JSON line on stdout, flushed (a front end reads them as they come)."""
    print(dumps(obj, indent=None), flush=True)


def _print_summary(results: list[dict]) -> None:
    counts = {s: sum(r["status"] == s for r in results) for s in ("done", "skipped", "failed")}
    print(f"{len(results)} tasks: {counts['done']} done, {counts['skipped']} skipped, {counts['failed']} failed")
    not_ready = [r for r in results if r["status"] == "skipped" and r["reason"] != "up to date"]
    for r in not_ready[:20]:
        print(f"  skipped {r['key']}: {r['reason']}")
    if len(not_ready) > 20:
        print(f"  ... {len(not_ready) - 20} more skipped (see --json)")
    for r in results:
        if r["status"] == "failed":
            print(f"pop3d batch: failed: {r['key']}: {r['error']}", file=sys.stderr)
