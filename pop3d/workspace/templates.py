"""The one reader and writer of the keypoint templates (methods of :class:`~pop3d.workspace.Workspace`).

Files (workspace ``Data/``), written together by :func:`write_templates` as one
:func:`pop3d.atomic.commit_set` under the workspace lock:

==================================  ==============================================================
``<bird>.template.json``            native template: every keypoint's status, reason, point, covariance
``<bird>.customFeatures.txt``       the placed keypoints in the reference format
``<T>.customFeatures.txt``          all birds' placed keypoints (reference)
``<T>.template_status.csv``         one row per bird and keypoint (read by export)
``<T>.timing.json``                 sync model and time offset found with the templates
==================================  ==============================================================

Parsers and formatters of the text are in :mod:`pop3d.pipeline.template_files` and
:mod:`pop3d.io.pipeline_files`; only this module opens the files. Every read records
the file's fingerprint (``ws.reads``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import commit_set, write_bytes
from ..errors import FormatError, Pop3dError
from ..lock import workspace_lock
from ..names import check_name
from ..pipeline.template_files import GOOD, read_template_json, write_template_json, write_template_status
from ..pipeline.template_files import read_template_status as parse

__all__ = ["custom_features_path", "template_status_path", "timing_path", "read_template", "read_template_doc",
           "read_template_status", "read_timing", "write_templates", "write_custom_features"]


def custom_features_path(ws, bird: str, folder: str | Path | None = None) -> Path:
    """``Data/<bird>.customFeatures.txt`` (or in ``folder``, another sequence's ``Data/``)."""
    base = Path(folder) if folder is not None else ws.root / "Data"
    return base / f"{check_name(bird, 'bird')}.customFeatures.txt"


def template_status_path(ws) -> Path:
    """``Data/<T>.template_status.csv``."""
    return ws.root / "Data" / f"{ws.trial}.template_status.csv"


def timing_path(ws) -> Path:
    """``Data/<T>.timing.json``."""
    return ws.root / "Data" / f"{ws.trial}.timing.json"


def read_template(ws, bird: str, folder: str | Path | None = None, with_status: bool = False):
    """The placed keypoints of ``bird``: keypoint name -> (3,) body mm, or None without a template.

    ``folder``: another ``Data/`` folder (a sequence of the same bird-day) instead of this
    workspace's. The native ``<bird>.template.json`` wins; else the reference
    ``<bird>.customFeatures.txt`` (every keypoint there counts as good).
    ``with_status``: return ``(points, {name: status})``.
    """
    from ..io.pipeline_files import read_custom_features  # pandas: deferred, +0.45 s on `pop3d --help`

    native = (Path(folder) / f"{check_name(bird, 'bird')}.template.json" if folder is not None
              else ws.template_path(bird))
    ref = custom_features_path(ws, bird, folder)
    if native.exists():
        ws.note_read(native)
        return read_template_json(native, with_status=with_status)
    if ref.exists():
        ws.note_read(ref)
        pts = read_custom_features(ref, bird=bird)
        return (pts, {k: GOOD for k in pts}) if with_status else pts
    ws.note_read(native)
    return None


def read_template_doc(ws, bird: str) -> dict | None:
    """The whole native template of ``bird`` (``Data/<bird>.template.json``) as a dict, or None.

    Each ``keypoints`` entry has ``status``, ``reason``, ``uncertainty_mm``, ``n_views``,
    ``n_frames``, ``p_beyond`` and, for placed keypoints, ``xyz_mm`` (3,) body mm and
    ``cov_mm2`` (3, 3) mm^2 (``None`` for refused ones).
    """
    p = ws.template_path(bird)
    ws.note_read(p)
    if not p.exists():
        return None
    read_template_json(p)  # checks the points (names the file on a malformed one)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise FormatError(p, f"not a pop3d keypoint template ({exc})") from None


def read_template_status(ws) -> dict | None:
    """(bird, keypoint) -> {status, uncertainty_mm, n_views, reason} of ``Data/<T>.template_status.csv``,
    or None without one."""

    p = template_status_path(ws)
    ws.note_read(p)
    return parse(p) if p.exists() else None


def read_timing(ws) -> dict:
    """Sync model and time offset (mo-cap frames) of ``Data/<T>.timing.json``; defaults without one."""
    p = timing_path(ws)
    ws.note_read(p)
    if not p.exists():
        return {"model": "auto", "offset_mocap_frames": 0.0}
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        float(doc["offset_mocap_frames"])
        str(doc["model"])
    except (ValueError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise FormatError(p, f"not a pop3d timing file ({exc})") from None
    return doc


def write_templates(ws, sol, birds, keypoint_names, timing: dict, provenance: dict | None = None) -> list[Path]:
    """Write every template file of one solve (module docstring) as one set; returns the paths.

    ``sol``: a :class:`~pop3d.pipeline.template.TemplateSolution` over ``birds`` (B) and
    ``keypoint_names`` (K); ``timing``: the JSON of ``<T>.timing.json``. Before pop3d first
    overwrites a ``<bird>.customFeatures.txt`` it did not write, the original is kept as
    ``<bird>.customFeatures.txt.orig``.
    """
    from ..io.pipeline_files import write_custom_features as write_ref  # pandas: deferred, +0.45 s on `pop3d --help`

    if sol.points.shape[:2] != (len(birds), len(keypoint_names)):
        raise Pop3dError(f"template solution has shape {sol.points.shape[:2]}, expected "
                         f"({len(birds)}, {len(keypoint_names)}) birds x keypoints")
    out, lines = [], []
    with workspace_lock(ws.root), commit_set(ws.root) as files:
        out.append(files.write_text(ws.path("Data", timing_path(ws).name), json.dumps(timing, indent=1) + "\n"))
        for b, bird in enumerate(birds):
            kps = {k: sol.points[b, i] for i, k in enumerate(keypoint_names) if np.isfinite(sol.points[b, i]).all()}
            if kps:
                ref = ws.path("Data", custom_features_path(ws, bird).name)
                _keep_original(ref, ws.template_path(bird))
                out.append(write_ref(ref, bird, kps, files=files))
                lines += [f"{bird}_{k}=" + ",".join(repr(float(v)) for v in p) for k, p in kps.items()]
            out.append(write_template_json(ws.path("Data", ws.template_path(bird).name), bird, keypoint_names, sol,
                                           b, provenance, files=files))
        out.append(files.write_text(ws.path("Data", f"{ws.trial}.customFeatures.txt"), "\n".join(lines) + "\n"))
        out.append(write_template_status(ws.path("Data", template_status_path(ws).name), birds, keypoint_names, sol,
                                         files=files))
    return [Path(p) for p in out]


def write_custom_features(ws, bird: str, keypoints: dict, files=None) -> Path:
    """Write a reference keypoint template ``Data/<bird>.customFeatures.txt`` (e.g. a synthetic session's).

    ``keypoints``: name without the bird prefix -> (3,) body mm; ``files``: a FileSet to stage it in.
    """
    from ..io.pipeline_files import write_custom_features as write_ref  # pandas: deferred, +0.45 s on `pop3d --help`

    return write_ref(ws.path("Data", custom_features_path(ws, bird).name), bird, keypoints, files=files)


def _keep_original(ref: Path, native: Path) -> None:
    """Keep a template pop3d did not write (no native file beside it) as ``<name>.orig``, once."""
    orig = ref.with_name(ref.name + ".orig")
    if ref.exists() and not orig.exists() and not native.exists():
        write_bytes(orig, ref.read_bytes())
