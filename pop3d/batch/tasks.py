"""What runs on a Dask worker: one batch task (a sequence x step, x camera for video steps).

:func:`run_task` takes the task dict of :mod:`pop3d.batch.plan` and the status records of
its dependencies, and returns a small status record; it never raises, so one broken
sequence cannot stop the others. Each step function here returns
``(inputs, outputs, summary)`` after calling the same library functions as the
single-sequence command (``pop3d video-index``, ``proxies``, ``run``, ``qa``,
``gapfill-eval``), or raises :class:`NotReady` when the sequence lacks what the step needs.
"""

from __future__ import annotations

import errno
import json
import time
import traceback
import warnings
from pathlib import Path

from ..errors import Pop3dError
from ..io.layout import mocap_data_dir
from ..jsonsafe import dumps, plain
from ..workspace import Workspace
from .records import fingerprints, forget_record, read_record, record_path, stale_reason, write_record

__all__ = ["run_task", "NotReady", "STEP_INPUTS"]


class NotReady(Exception):
    """The sequence is not ready for this step (the task is ``skipped`` with this reason)."""


def _result(task: dict, status: str, error: str | None = None, kind: str | None = None,
            reason: str | None = None, t0: tuple | None = None, summary: dict | None = None) -> dict:
    wall, cpu = (time.perf_counter() - t0[0], time.process_time() - t0[1]) if t0 else (0.0, 0.0)
    return {"key": task["key"], "sequence": task["sequence"], "step": task["step"], "camera": task["camera"],
            "status": status, "error": error, "kind": kind, "reason": reason,
            "seconds": round(wall, 3), "cpu_s": round(cpu, 3), "summary": summary or {}}


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _classify(exc: BaseException) -> tuple[str, str]:
    """(kind, one-line message): input (exit 2), environment (3), empty (4) or bug (1)."""
    if isinstance(exc, Pop3dError):
        kind = {3: "environment", 4: "empty"}.get(getattr(exc, "exit_code", 2), "input")
        return kind, _one_line(exc)
    if isinstance(exc, MemoryError) or (isinstance(exc, OSError) and exc.errno in (
            errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EDQUOT)):
        return "environment", f"{type(exc).__name__}: {_one_line(exc)}"
    frame = traceback.extract_tb(exc.__traceback__)[-1:] or None
    where = f" (at {Path(frame[0].filename).name}:{frame[0].lineno})" if frame else ""
    return "bug", f"{type(exc).__name__}: {_one_line(exc)}{where}"


def run_task(task: dict, *dependencies: dict) -> dict:
    """Run one task unless its record is current; return its status record (never raises).

    Parameters
    ----------
    task : dict, from :func:`pop3d.batch.plan.plan_tasks` (plus ``force``: ignore records).
    dependencies : status records of the tasks it depends on.

    Returns
    -------
    dict with ``key, sequence, step, camera, status`` (done | skipped | failed), ``error``
    (one line), ``kind`` (input | environment | empty | bug | dependency), ``reason``
    (why it was skipped, or why it ran again), ``seconds`` (wall), ``cpu_s`` (CPU time of the
    worker process) and a small ``summary``.
    """
    t0 = (time.perf_counter(), time.process_time())
    failed = [d for d in dependencies if d.get("status") == "failed"]
    if failed:
        res = _result(task, "failed", f"not run: {failed[0]['key']} failed: {failed[0]['error']}", "dependency")
        res["blocked_by"] = failed[0]["key"]
        return res
    try:
        params = json.loads(json.dumps(task.get("params") or {}))
        seq = Path(task["sequence_path"])
        ws = Workspace(seq, task.get("workspace"))
        inputs = fingerprints(STEP_INPUTS[task["step"]](task, seq, ws), seq)
        rec = record_path(ws.root, task["step"], task["camera"])
        why = "--force" if task.get("force") else stale_reason(read_record(rec), params, inputs, seq)
        if why is None:
            return _result(task, "skipped", reason="up to date", t0=t0)
        forget_record(ws.root, task["step"], task["camera"])   # outputs about to change: no stale claim
        with warnings.catch_warnings():  # numpy's empty-slice warnings would flood the terminal from every worker
            warnings.simplefilter("ignore", RuntimeWarning)
            outputs, summary = STEPS[task["step"]](task, seq, ws, params)
        write_record(ws.root, task["step"], task["camera"], params, inputs, outputs, seq, summary)
        return _result(task, "done", reason=why, t0=t0, summary=summary)
    except NotReady as exc:
        return _result(task, "skipped", reason=_one_line(exc), t0=t0)
    except Exception as exc:  # noqa: BLE001 - a task reports, it never takes the batch down
        kind, msg = _classify(exc)
        return _result(task, "failed", msg, kind, t0=t0)


# ----- inputs of each step (fingerprinted before it runs) -------------------------------
def _files(folder: Path, pattern: str = "*") -> list[Path]:
    return sorted(p for p in folder.glob(pattern) if p.is_file()) if folder.is_dir() else []


def _video_inputs(task, seq, ws) -> list[Path]:
    video = Path(task["video"])
    if not video.is_file():
        raise NotReady(f"no video {video.relative_to(seq) if video.is_relative_to(seq) else video}")
    return [video]


def _clicks(seq: Path, ws: Workspace) -> list[Path]:
    data = ws.root / "Data"
    native = data / f"{seq.name}.annotations.csv"
    return [native] if native.is_file() else _files(data, f"Cam*_{seq.name}.csv")


def _run_inputs(task, seq, ws) -> list[Path]:
    clicks = _clicks(seq, ws)
    if not clicks:
        raise NotReady(f"no manual clicks ({ws.root / 'Data' / (seq.name + '.annotations.csv')} or "
                       "CamN_<trial>.csv): click in the app or run `pop3d annotate-sim`")
    data = mocap_data_dir(seq)
    return clicks + _files(seq / "CalibrationInfo") + _files(data, "*.mp") + _files(data, "Raw3DTrackingData.csv")


def _predictions_folder(task, seq) -> Path:
    p = Path(task["params"].get("predictions") or "Predictions")
    return p if p.is_absolute() else seq / p


def _points_inputs(seq, ws) -> list[Path]:
    return _files(ws.root / "Annotation") + _files(seq / "Annotation", "*Keypoint*.csv") + \
        _files(seq / "Annotation", "*BBox.csv") + _files(seq / "CalibrationInfo")


def _qa_inputs(task, seq, ws) -> list[Path]:
    pred = _files(_predictions_folder(task, seq))
    if not pred:
        raise NotReady(f"no predictions for detector QA in {_predictions_folder(task, seq)}")
    data = mocap_data_dir(seq)
    return pred + _points_inputs(seq, ws) + _files(data, "*.mp") + _files(data, "Raw3DTrackingData.csv")


def _gapfill_inputs(task, seq, ws) -> list[Path]:
    return _files(_predictions_folder(task, seq)) + _points_inputs(seq, ws)


def _export_inputs(task, seq, ws) -> list[Path]:
    """Everything :func:`pop3d.export.loading.load_source` may read, plus the videos when cutting images."""
    from ..io.dataset import camera_names
    from ..io.layout import sequence_files
    from ..io.metadata import METADATA_NAME

    files = _files(seq / "Annotation") + _files(seq / "CalibrationInfo") + _files(ws.root / "Annotation") + \
        _files(ws.root / "Data") + _files(ws.root / "QA") + _files(seq.parent.parent, METADATA_NAME)
    if task["params"]["options"].get("images"):
        videos = [Path(sequence_files(seq, seq.name, c)["video"]) for c in camera_names(seq, seq.name)]
        files += [p for p in videos if p.is_file()]
    return files


def _merge_inputs(task, out, ws) -> list[Path]:
    from ..export.shards import shard_manifest

    return [p for s in task["params"]["sequences"] if (p := shard_manifest(out, s)) is not None]


STEP_INPUTS = {"video-index": _video_inputs, "proxies": _video_inputs, "run": _run_inputs,
               "qa": _qa_inputs, "gapfill": _gapfill_inputs, "export": _export_inputs,
               "export-merge": _merge_inputs}


# ----- the steps ---------------------------------------------------------------------
def _step_video_index(task, seq, ws, params):
    from ..video.index import load_index, sidecar_path

    idx = load_index(task["video"], rebuild=bool(params.get("rebuild")))
    side = sidecar_path(task["video"])
    side = side if side.exists() else sidecar_path(task["video"], in_cache=True)
    return [side], {"frames": idx.n_frames, "fps": float(idx.fps), "gaps": int(len(idx.gaps()))}


def _step_proxies(task, seq, ws, params):
    from ..video.proxy import make_proxies

    proxy = make_proxies([task["video"]], ws, int(params.get("width", 960)),
                         threads=params.get("threads", "auto"))[0]
    return [proxy], {"proxy": str(proxy)}


def _step_run(task, seq, ws, params):
    from ..pipeline import steps

    ctx = steps.open_context(seq, task.get("workspace"))
    poses = steps.step_poses(ctx, float(params.get("smooth", 0.0)))
    store = steps.load_annotations(ctx)
    tri = steps.step_triangulate(ctx, store)
    offset = params.get("time_offset", "auto")
    offset = offset if offset in ("auto", "none") else float(offset)
    tpl = steps.step_template(ctx, store, poses, params.get("sigma_px"), offset, params.get("sync_model", "auto"),
                              params.get("max_uncertainty"), params.get("good_uncertainty"))
    prop = steps.step_propagate(ctx, poses, params.get("templates"), bool(params.get("clamp", False)))
    data = ws.data_dir()
    outputs = [data / f"{seq.name}.poses.npz", data / f"{seq.name}.triangulated.csv",
               ws.timing_path(), *prop["files"]]
    return outputs, {"triangulated": tri["triangulated"], "placed": tpl["placed"], "keypoints": tpl["keypoints"],
                     "frames": prop["frames"], "visible_fraction": round(prop["visible_fraction"], 4)}


def _with_workspace_points(seq_obj, workspace):
    """The sequence with pop3d's propagation when the workspace has it (as ``pop3d qa --points auto``)."""
    from ..qa.step import choose_points

    return choose_points(seq_obj, "auto", Workspace(seq_obj.path, workspace))


def _load_predictions(task, seq_obj, seq):
    from ..qa.predictions import load_predictions

    folder = _predictions_folder(task, seq)
    if not _files(folder):
        return None
    return load_predictions(folder, seq_obj.camera_names, seq_obj.birds, seq_obj.species.keypoint_names,
                            seq_obj.n_frames, mapping=task["params"].get("mapping"))


def _step_qa(task, seq, ws, params):
    from ..qa.flags import FlagConfig
    from ..qa.step import step_qa

    cfg = FlagConfig(**{k: params[k] for k in ("alpha", "max_outlier_fraction", "min_keypoints", "min_cameras",
                                               "likelihood_threshold") if k in params})
    folder = _predictions_folder(task, seq)
    out = step_qa(seq, workspace=task.get("workspace"), predictions=folder if _files(folder) else None,
                  mapping=params.get("mapping"), cfg=cfg, plots=bool(params.get("plots", False)))
    return list(out.files.values()), {"points": out.points, "flag_rows": int(len(out.result.flags)),
                                      "filtered_percent": out.result.summary.get("filtered_percent")}


def _gapfill_points(seq, workspace):
    """(sequence without 2D or boxes, (F, B, P, 3) mo-cap points, their source name) for ``gapfill``.

    The points of ``pop3d qa --points auto``: the workspace's propagation when it has one,
    else the published Keypoint3D (``read_sequence(tables="3d")``). Only the 3D is kept: at
    36,000 frames x 10 birds the 2D and boxes are ~0.4 GB the evaluation never reads.
    """
    from ..io.dataset import read_sequence

    bare = read_sequence(seq, tables="none")
    chosen, source = _with_workspace_points(bare, workspace)
    if source == "published":
        return bare, read_sequence(seq, tables="3d").points3d, source
    return bare, chosen.points3d, source


def _step_gapfill(task, seq, ws, params):
    from ..atomic import commit_set
    from ..qa.gapfill_eval import (METHODS, SequenceTooShort, detection_views, evaluate_gapfill, removed_pairs,
                                   triangulate_views)

    seq_obj, points3d, source = _gapfill_points(seq, task.get("workspace"))
    seed, threshold = int(params.get("seed", 0)), float(params.get("likelihood", 0.8))
    try:
        removed = removed_pairs(points3d.shape[0], points3d.shape[1], seed)
        pred = _load_predictions(task, seq_obj, seq)
        views = detection_views(pred, removed, threshold=threshold) if pred is not None else None
        del pred                  # ~0.3 GB at 36,000 frames x 10 birds: only the views are triangulated
        det = triangulate_views(views, seq_obj.cameras) if views is not None else None
        del views
        res = evaluate_gapfill(points3d, seq_obj.species, None, seq_obj.cameras, seed=seed,
                               methods=METHODS if det is not None else ("linear", "spline"),
                               likelihood_threshold=threshold, progress=False, detections=det)
    except SequenceTooShort as exc:
        raise NotReady(_one_line(exc)) from None
    out = {**res.as_dict(), "sequence": seq.name, "points": source, "against": "mocap",
           "provenance": ws.provenance("gapfill-eval", params)}
    target = ws.path("QA", "gapfill_eval.json")
    with commit_set(ws.root) as files:
        files.write_text(target, dumps(out, indent=1) + "\n")
    return [target], {"points": source, "mean_rmse_mm": plain(out["mean_rmse_mm"])}


def _step_export(task, seq, ws, params):
    from ..errors import EmptyResultError
    from ..export.shards import export_shard, options_from_dict

    try:
        summary = export_shard(seq, task.get("workspace"), options_from_dict(params["options"]), params["units"])
    except EmptyResultError as exc:
        raise NotReady(f"nothing of this sequence is exported ({_one_line(exc)})") from None
    counts = {s: c["images"] for s, c in summary["counts"].items()}
    return [Path(p) for p in summary["outputs"]], {"images": counts, "shard": str(Path(summary["out"]))}


def _step_export_merge(task, out, ws, params):
    from ..export.shards import merge_shards

    res = merge_shards(out, params["sequences"], params["units"])
    return [Path(p) for p in res["outputs"]], {"shards": res["shards"], "leaks": res["leakage"]["leaks"],
                                               "images": {s: c["images"] for s, c in res["counts"].items()}}


STEPS = {"video-index": _step_video_index, "proxies": _step_proxies, "run": _step_run, "qa": _step_qa,
         "gapfill": _step_gapfill, "export": _step_export, "export-merge": _step_export_merge}
