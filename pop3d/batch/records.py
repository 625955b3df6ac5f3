"""Resumption records: what a finished batch task read, with which parameters, and what it wrote.

One JSON file per task in the sequence's workspace, ``batch/<step>[-<camera>].json``::

    {"pop3d": "0.1.0", "step": "run", "camera": null, "params": {...},
     "inputs": [Fingerprint.to_dict(), ...], "outputs": ["POP3DAP_Data/...", ...],
     "summary": {...}, "finished": "2026-12-17T10:00:00+00:00"}

A task is skipped when its record is *current*: same pop3d version and parameters,
the same set of input files with unchanged content (:mod:`pop3d.fingerprint`), and
every output still present. Paths are relative to the sequence folder (absolute
outside it), so a dataset copied or mounted elsewhere keeps its records. Records
are committed with :func:`pop3d.atomic.commit_set` under :func:`pop3d.lock.workspace_lock`,
after the step's own outputs, so a task killed midway has no record and runs again.
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

from .._version import __version__
from ..atomic import commit_set
from ..fingerprint import Fingerprint, fingerprint
from ..lock import workspace_lock

__all__ = ["record_path", "read_record", "stale_reason", "write_record", "forget_record", "fingerprints"]

RECORD_FOLDER = "batch"


def record_path(workspace_root, step: str, camera: str | None = None) -> Path:
    """``<workspace>/batch/<step>[-<camera>].json``."""
    name = step + (f"-{camera}" if camera else "")
    return Path(workspace_root) / RECORD_FOLDER / f"{name}.json"


def _relative(path, base) -> str:
    """``path`` relative to ``base`` when inside it (records survive a moved or re-mounted root)."""
    p = Path(path).resolve()
    return str(p.relative_to(base)) if p.is_relative_to(base) else str(p)


def fingerprints(paths, base) -> list[dict]:
    """Fingerprints of ``paths`` (sorted, de-duplicated) as plain dicts, paths relative to ``base``."""
    base = Path(base).resolve()
    out = []
    for rel in sorted({_relative(p, base) for p in paths}):
        d = fingerprint(base / rel).to_dict()
        out.append({**d, "path": rel})
    return out


def read_record(path) -> dict | None:
    """The record at ``path``; None when absent or unreadable (the task then runs again)."""
    try:
        rec = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return rec if isinstance(rec, dict) else None


def stale_reason(record: dict | None, params: dict, inputs: list[dict], base) -> str | None:
    """Why the task must run again (None: the record is current and the task can be skipped).

    Parameters
    ----------
    record : dict or None, from :func:`read_record`.
    params : dict, the task's parameters now.
    inputs : list of dict, the fingerprints of its inputs now (:func:`fingerprints`).
    base : Path, the folder that relative paths in the record start from (the sequence).
    """
    if record is None:
        return "no record of a finished run"
    if record.get("pop3d") != __version__:
        return f"made by pop3d {record.get('pop3d')}, this is {__version__}"
    if record.get("params") != params:
        return "parameters changed"
    old = {d.get("path"): Fingerprint.from_dict(d) for d in record.get("inputs", []) if isinstance(d, dict)}
    new = {d["path"]: Fingerprint.from_dict(d) for d in inputs}
    if set(old) != set(new):
        return "the set of input files changed"
    for path, fp in new.items():
        if not fp.same_content(old[path]):
            return f"input changed: {path}"
    for out in record.get("outputs", []):
        if not (Path(base) / out).exists():
            return f"output missing: {out}"
    return None


def write_record(workspace_root, step: str, camera: str | None, params: dict, inputs: list[dict],
                 outputs, base, summary: dict | None = None) -> Path:
    """Commit the record of a finished task (under the workspace lock); paths relative to ``base``."""
    root = Path(workspace_root)
    base = Path(base).resolve()
    path = record_path(root, step, camera)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = {"pop3d": __version__, "step": step, "camera": camera, "params": params, "inputs": inputs,
           "outputs": sorted({_relative(p, base) for p in outputs}), "summary": summary or {},
           "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    with workspace_lock(root), commit_set(root) as files:
        files.write_text(path, json.dumps(rec, indent=1, default=str) + "\n")
    return path


def forget_record(workspace_root, step: str, camera: str | None = None) -> None:
    """Remove a task's record before it runs again (a failed rerun must not leave an old claim)."""
    root = Path(workspace_root)
    path = record_path(root, step, camera)
    if path.exists():
        with workspace_lock(root):
            path.unlink(missing_ok=True)
