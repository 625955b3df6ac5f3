"""The export manifest: everything needed to reproduce an export.

``manifest.json`` is written *last*; its presence marks a finished export.
It records the software (pop3d, Python, numpy, OpenCV, PyAV versions), the
command line, the inputs (path, size and sha256; files larger than
``full_hash_limit`` get ``sha256_head_tail``, the hash of their size and first
and last 8 MiB, so hashing 4K videos does not dominate the export), the
selection and image parameters, counts per split, exclusions and their
explanation (:mod:`pop3d.export.explain`), the leakage report, and the annotation
files written (with sha256).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import platform
import sys
from pathlib import Path

from .._version import __version__
from ..atomic import write_text
from ..video.probe import backend_version

__all__ = ["file_hash", "build_manifest", "write_manifest", "MANIFEST"]

MANIFEST = "manifest.json"
_CHUNK = 8 << 20


def file_hash(path, full_hash_limit: int = 256 << 20) -> dict:
    """Identify a file: path, size and a sha256 (whole file, or head + tail when large)."""
    p = Path(path)
    size = p.stat().st_size
    h = hashlib.sha256()
    with p.open("rb") as fh:
        if size <= full_hash_limit:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
            return {"path": str(p.resolve()), "size": size, "sha256": h.hexdigest()}
        h.update(str(size).encode())
        h.update(fh.read(_CHUNK))
        fh.seek(size - _CHUNK)
        h.update(fh.read(_CHUNK))
    return {"path": str(p.resolve()), "size": size, "sha256_head_tail": h.hexdigest()}


def _versions() -> dict:
    import cv2
    import numpy as np

    out = {"pop3d": __version__, "python": platform.python_version(), "numpy": np.__version__,
           "opencv": cv2.__version__}
    out["av"] = backend_version()
    return out


def build_manifest(selection, fmt: str, out, outputs, params: dict, images: dict | None,
                   hash_videos: bool = True) -> dict:
    """The manifest dictionary.

    Parameters
    ----------
    selection : Selection
    fmt : str, export format.
    out : Path, export folder.
    outputs : list of Path, annotation files written.
    params : dict, image / crop / format parameters.
    images : dict or None, counts from :func:`pop3d.export.images.extract_images`.
    hash_videos : bool, hash the videos that images were cut from.
    """
    out = Path(out)
    inputs, seen = [], set()
    im = selection.images
    used = {(int(s), int(c)) for s, c in zip(im["source"], im["camera"])}
    for si, src in enumerate(selection.sources):
        files = list(src.inputs)
        if hash_videos and images is not None and src.video_paths:
            files += [p for c, p in enumerate(src.video_paths) if (si, c) in used and p]
        for p in files:
            if Path(p).exists() and str(Path(p).resolve()) not in seen:
                seen.add(str(Path(p).resolve()))
                inputs.append(file_hash(p))
    rel = []
    for p in outputs:
        p = Path(p)
        if p.is_file():
            rel.append({**file_hash(p), "path": str(p.relative_to(out))
                        if p.is_relative_to(out) else str(p)})
    return {
        "software": _versions(),
        "command": sys.argv,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "format": fmt,
        "sources": [{"name": s.name, "path": str(s.path) if s.path else None,
                     "keypoints": s.keypoint_source, "visibility": s.visibility_source,
                     "frames": s.n_frames, "birds": list(s.birds), "cameras": list(s.camera_names)}
                    for s in selection.sources],
        "inputs": inputs,
        "selection": selection.options.to_dict(),
        "parameters": params,
        "counts": selection.counts(),
        "excluded": selection.excluded,
        "explain": selection.explain,
        "leakage": selection.leakage,
        "split_members": selection.members,
        "images": images,
        "outputs": rel,
    }


def write_manifest(manifest: dict, out) -> Path:
    """Write ``manifest.json`` (atomically)."""
    return write_text(Path(out) / MANIFEST, json.dumps(manifest, indent=1, default=str) + "\n")
