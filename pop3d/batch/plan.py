"""The batch plan: which task (sequence x step, x camera for the video steps) depends on which.

A task is a plain dict (it travels to a Dask worker as is)::

    {"key": "run:Sequence1_n01_07072022", "sequence": "Sequence1_n01_07072022",
     "sequence_path": "/data/Pigeon01/Sequence1_n01_07072022", "step": "run",
     "camera": None, "video": None, "workspace": None, "params": {...}, "deps": [...]}

Dependencies are between the steps of one sequence, in the order of :data:`STEPS`:
``proxies`` of a camera needs that camera's ``video-index``; ``qa`` and ``gapfill``
need ``run`` (they check its propagation); ``export`` (one shard per sequence) needs
``run`` and ``qa`` (their keypoints and flags). Only the steps asked for are planned; a
step whose prerequisite is not in the batch uses what is already in the workspace.

``export`` also plans one ``export-merge`` task (``sequence`` None) that depends on every
shard and merges them into the export folder (:mod:`pop3d.export.shards`). Its
parameters hold the split units of the whole root (every sequence name and bird ID),
listed here, before any task runs, so each shard assigns the same splits as
``pop3d export ROOT``.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import Pop3dError

__all__ = ["STEPS", "VIDEO_STEPS", "MERGE_KEY", "parse_steps", "plan_tasks", "task_key"]

#: Every batch step, in dependency order.
STEPS = ("video-index", "proxies", "run", "qa", "gapfill", "export")
#: Steps planned once per camera.
VIDEO_STEPS = ("video-index", "proxies")
_NEEDS = {"proxies": ("video-index",), "qa": ("run",), "gapfill": ("run",), "export": ("run", "qa")}
#: Key of the task that merges the export shards.
MERGE_KEY = "export-merge"


def parse_steps(text: str) -> list[str]:
    """``"run,qa"`` -> ``["run", "qa"]`` in dependency order; unknown names raise Pop3dError."""
    wanted = [s.strip() for s in str(text).split(",") if s.strip()]
    unknown = [s for s in wanted if s not in STEPS]
    if unknown or not wanted:
        raise Pop3dError(f"--steps: unknown step(s) {', '.join(unknown) or '(none given)'}; "
                         f"choose from {', '.join(STEPS)}")
    return [s for s in STEPS if s in wanted]


def task_key(step: str, sequence: str, camera: str | None = None) -> str:
    """Unique, readable key of a task (also its Dask key)."""
    return f"{step}:{sequence}" + (f":{camera}" if camera else "")


def sequence_folders(root) -> list[Path]:
    """The sequence folders of a dataset root (or the one sequence ``root`` is)."""
    from ..io.metadata import find_sequences

    root = Path(root)
    if not root.is_dir():
        raise Pop3dError(f"{root}: no such folder")
    if (root / "CalibrationInfo").is_dir():
        return [root.resolve()]
    found = [p.resolve() for p in find_sequences(root)]
    missing = [p.name for p in found if not p.is_dir()]
    if missing:
        raise Pop3dError(f"{root}: the metadata names sequences without a folder: {', '.join(missing[:5])}")
    return found


def plan_tasks(root, steps, params: dict | None = None, workspace_root=None) -> list[dict]:
    """Every task of the batch, prerequisites first.

    Parameters
    ----------
    root : Path
        Dataset root (``Pop3DMetadata.csv`` + ``PigeonNN/<trial>/``) or one sequence folder.
    steps : list of str
        Steps among :data:`STEPS` (see :func:`parse_steps`).
    params : dict, optional
        Per-step parameters, ``{step: {name: value}}`` (plain JSON values); ``export``
        needs ``{"options": ExportOptions as a plain dict}`` (:func:`pop3d.export.shards.options_to_dict`).
    workspace_root : Path, optional
        Workspaces go to ``<workspace_root>/<trial>`` instead of ``<sequence>/POP3DAP_Data``.
    """
    from ..io.dataset import camera_names
    from ..io.layout import sequence_files
    from ..names import check_name

    params = {k: dict(v) for k, v in (params or {}).items()}
    tasks: list[dict] = []
    folders = sequence_folders(root)
    if "export" in steps:
        from ..export.shards import check_shard_format, export_units

        if not (params.get("export") or {}).get("options"):
            raise Pop3dError("--steps export needs the export options (--format and --out)")
        check_shard_format(params["export"]["options"]["format"])
        params["export"]["units"] = export_units(folders)
    for seq in folders:
        check_name(seq.name, "sequence", where=str(seq))
        ws = str(Path(workspace_root) / seq.name) if workspace_root is not None else None
        cams = camera_names(seq, seq.name)
        for step in steps:
            for cam in (cams if step in VIDEO_STEPS else [None]):
                deps = [task_key(d, seq.name, cam) for d in _NEEDS.get(step, ()) if d in steps]
                tasks.append({
                    "key": task_key(step, seq.name, cam), "sequence": seq.name,
                    "sequence_path": str(seq), "step": step, "camera": cam,
                    "video": str(sequence_files(seq, seq.name, cam)["video"]) if cam else None,
                    "workspace": ws, "params": dict(params.get(step, {})), "deps": deps})
    if "export" in steps:
        tasks.append(_merge_task(folders, tasks, params["export"]))
    return tasks


def _merge_task(folders, tasks, export: dict) -> dict:
    """The task that merges the shards (its record lives in ``<out>/.shards/batch/``)."""
    from ..export.shards import SHARDS

    out = Path(export["options"]["out"]).resolve()
    return {"key": MERGE_KEY, "sequence": None, "sequence_path": str(out), "step": MERGE_KEY, "camera": None,
            "video": None, "workspace": str(out / SHARDS),
            "params": {**export, "sequences": [f.name for f in folders]},
            "deps": [t["key"] for t in tasks if t["step"] == "export"]}
