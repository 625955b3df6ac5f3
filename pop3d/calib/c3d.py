"""C3D reader (via ezc3d).

Conventions converted from: C3D stores points as (4, M, T) with a residual per
sample (negative = not seen) in ``POINT:UNITS`` (usually mm). The header keeps
the first frame number 1-based; ezc3d reports it 0-based, so the file's own
frame number is ezc3d's ``first_frame + 1``. Vicon also writes
``TRIAL:ACTUAL_START_FIELD`` (two 16-bit words), which is used when present
because the header word overflows past frame 65535.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pop3d.errors import FormatError
from pop3d.mocap import MocapData

from .vicon import UNIT_TO_MM

__all__ = ["read_c3d", "write_c3d"]

_C3D_KEY = 0x50


def _check_header(path: Path) -> None:
    try:
        head = path.read_bytes()[:512]
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    if len(head) < 512 or head[1] != _C3D_KEY or head[0] < 2:
        raise FormatError(path, "not a C3D file (bad header block); the file may be corrupt or truncated")


def _param(c, group: str, name: str, default=None):
    try:
        return c["parameters"][group][name]["value"]
    except KeyError:
        return default


def _first_frame(c) -> int:
    start = _param(c, "TRIAL", "ACTUAL_START_FIELD")
    if start is not None and len(start) >= 2:
        lo, hi = int(start[0]) & 0xFFFF, int(start[1]) & 0xFFFF
        return lo + (hi << 16)
    return int(c["header"]["points"]["first_frame"]) + 1


def _check_size(path: Path, c) -> None:
    """Raise if the file is shorter than its header says (ezc3d pads silently)."""
    hp, ha = c["header"]["points"], c["header"]["analogs"]
    n_frames = int(hp["last_frame"]) - int(hp["first_frame"]) + 1
    start = _param(c, "POINT", "DATA_START", [0])
    scale = _param(c, "POINT", "SCALE", [-1.0])
    word = 4 if float(scale[0]) < 0 else 2
    by_frame = round(float(ha["frame_rate"]) / float(hp["frame_rate"])) if float(hp["frame_rate"]) > 0 else 0
    per_frame = int(hp["size"]) * 4 + int(ha["size"]) * by_frame
    need = (int(start[0]) - 1) * 512 + n_frames * per_frame * word
    have = path.stat().st_size
    if int(hp["size"]) and have < need:
        raise FormatError(path, f"file is truncated: {have} bytes, its header announces {need} "
                                f"({n_frames} frames of {int(hp['size'])} points)")


def read_c3d(path) -> MocapData:
    """Read marker trajectories from a C3D file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    MocapData
        ``labels`` (M,) from ``POINT:LABELS``, ``points`` (T, M, 3) float64 mm
        (NaN where the residual is negative or the sample is NaN), ``frames``
        (T,) the file's own frame numbers, ``rate`` Hz. Rigid-body rotations,
        if the file has a ``ROTATION`` group, are in ``extra["rotations"]``
        ((T, N, 4, 4) float64) with ``extra["rotation_labels"]``.

    Raises
    ------
    FormatError
        Corrupt or truncated file, missing rate, unknown units.
    """
    import ezc3d

    path = Path(path)
    _check_header(path)
    try:
        c = ezc3d.c3d(str(path))
    except (RuntimeError, ValueError, IndexError, OSError) as exc:
        raise FormatError(path, f"cannot read this C3D file ({exc}); it may be corrupt or truncated") from None
    _check_size(path, c)
    rate = float(c["header"]["points"]["frame_rate"])
    if not np.isfinite(rate) or rate <= 0:
        raise FormatError(path, f"POINT:RATE is {rate:g} Hz; the file gives no valid point rate")
    labels = [str(s).strip() for s in _param(c, "POINT", "LABELS", [])]
    data = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, M, T)
    if data.ndim != 3 or data.shape[1] != len(labels):
        raise FormatError(path, f"POINT:LABELS has {len(labels)} names but the data hold "
                                f"{data.shape[1] if data.ndim == 3 else 0} points")
    units = [str(u).strip() for u in _param(c, "POINT", "UNITS", [])] or ["mm"]
    if units[0] not in UNIT_TO_MM:
        raise FormatError(path, f"unknown POINT:UNITS {units[0]!r} (expected mm, cm or m)")
    points = np.moveaxis(data[:3], 0, -1).transpose(1, 0, 2) * UNIT_TO_MM[units[0]]  # (T, M, 3)
    resid = c["data"]["meta_points"].get("residuals")
    if resid is not None and np.size(resid):
        points[np.asarray(resid)[0].T < 0] = np.nan
    first = _first_frame(c)
    frames = first + np.arange(points.shape[0], dtype=np.int64)
    extra = {"units": units[0]}
    rot = np.asarray(c["data"].get("rotations", np.zeros((4, 4, 0, 0))))
    if rot.ndim == 4 and rot.shape[2] > 0:
        extra["rotations"] = np.moveaxis(rot, (0, 1), (2, 3)).transpose(1, 0, 2, 3)
        extra["rotation_labels"] = [str(s) for s in _param(c, "ROTATION", "LABELS", [])]
    return MocapData(labels, points, frames, rate, source=str(path), extra=extra)


def write_c3d(path, mocap: MocapData) -> Path:
    """Write ``mocap`` as a C3D file (mm, residual -1 for missing samples).

    Parameters
    ----------
    path : str or Path
    mocap : MocapData
    """
    import ezc3d

    from pop3d.atomic import atomic_write

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(mocap.rate)]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(mocap.labels)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    t, m = mocap.points.shape[:2]
    pts = np.ones((4, m, t))
    pts[:3] = mocap.points.transpose(2, 1, 0)
    c["data"]["points"] = pts
    first = int(mocap.first_frame)
    c["header"]["points"]["first_frame"] = max(first - 1, 0) if first < 65535 else 0
    c.add_parameter("TRIAL", "ACTUAL_START_FIELD", [first & 0xFFFF, first >> 16])
    path = Path(path)
    tmp = path.with_name(f".{path.name}.ezc3d.c3d")
    c.write(str(tmp))
    with atomic_write(path, "wb") as fh:
        fh.write(tmp.read_bytes())
    tmp.unlink()
    return path
