"""C3D reader and writer (via ezc3d), safe on untrusted files.

Conventions converted from: C3D stores points as (4, M, T) with a residual per
sample (negative = not seen) in ``POINT:UNITS`` (usually mm). The header keeps
the first frame number 1-based; ezc3d reports it 0-based, so the file's own
frame number is ezc3d's ``first_frame + 1``. Vicon also writes
``TRIAL:ACTUAL_START_FIELD`` / ``ACTUAL_END_FIELD`` (two 16-bit words each),
which are used when present because the header word overflows past frame 65535.

Untrusted files: the 512-byte header is parsed here first (key byte, parameter
block, processor type, point/analog counts, frame range, data start) and the
file must hold every frame its header announces (ezc3d pads a truncated file
and rewrites its own frame count, so the check uses the raw header). ezc3d
then parses the file in a child process (:func:`pop3d.guard.guarded`), so a
crash in the C++ parser is a one-line :class:`~pop3d.errors.FormatError`.
Labels must be valid text.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from pop3d.atomic import atomic_write
from pop3d.errors import FormatError
from pop3d.guard import guarded
from pop3d.mocap import MocapData

from .vicon import UNIT_TO_MM

__all__ = ["read_c3d", "write_c3d", "read_c3d_header"]

_C3D_KEY = 0x50
_PROCESSORS = {84: "<", 85: "<", 86: ">"}  # Intel, DEC (VAX floats), MIPS (big-endian)


def read_c3d_header(path: str | Path) -> dict:
    """The raw C3D header, parsed without ezc3d.

    Returns
    -------
    dict
        ``param_block`` (1-based 512-byte block), ``order`` ("<" or ">"),
        ``n_points``, ``analog_per_frame`` (analog samples per 3D frame, all
        channels), ``first``, ``last`` (1-based header frame numbers),
        ``scale`` (negative: float samples), ``data_start`` (block), ``rate`` Hz.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(512)
            size = path.stat().st_size
            if len(head) == 512 and 2 <= head[0] and (head[0] - 1) * 512 + 4 <= size:
                fh.seek((head[0] - 1) * 512)
                param = fh.read(4)
            else:
                param = b""
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except IsADirectoryError:
        raise FormatError(path, "is a folder, not a C3D file") from None
    if len(head) < 512 or head[1] != _C3D_KEY or head[0] < 2 or len(param) < 4:
        raise FormatError(path, "not a C3D file (bad header block); the file may be corrupt or truncated")
    order = _PROCESSORS.get(param[3])
    if order is None:
        raise FormatError(path, f"unknown C3D processor type {param[3]} (expected 84, 85 or 86)")
    words = struct.unpack(order + "9H", head[2:20])
    scale, = struct.unpack(order + "f", head[12:16])
    rate, = struct.unpack(order + "f", head[20:24])
    if param[3] == 85:  # DEC floats: IEEE bits, exponent offset by 2
        scale, rate = scale / 4.0, rate / 4.0
    n_points, analog, first, last = words[0], words[1], words[2], words[3]
    data_start = words[7]
    return {"param_block": head[0], "order": order, "n_points": n_points, "analog_per_frame": analog,
            "first": first, "last": last, "scale": float(scale), "data_start": data_start,
            "rate": float(rate), "size": size}


def _check_size(path: Path, h: dict, param_frames: int | None = None) -> int:
    """Frames the header announces; raise if the file holds fewer bytes than they need."""
    n_frames = h["last"] - h["first"] + 1
    if h["last"] == 0xFFFF and param_frames:  # the 16-bit header word overflowed
        n_frames = max(n_frames, param_frames)
    if n_frames < 0 or (h["n_points"] == 0 and h["analog_per_frame"] == 0 and n_frames > 0):
        raise FormatError(path, f"the header's frame range {h['first']}..{h['last']} is not valid")
    if h["data_start"] < 2 or not np.isfinite(h["scale"]):
        raise FormatError(path, f"the header's data start block {h['data_start']} is not valid")
    word = 4 if h["scale"] < 0 else 2
    per_frame = (h["n_points"] * 4 + h["analog_per_frame"]) * word
    need = (h["data_start"] - 1) * 512 + n_frames * per_frame
    if h["size"] < need:
        raise FormatError(path, f"file is truncated: {h['size']} bytes, its header announces {need} "
                                f"({n_frames} frames of {h['n_points']} points)")
    return n_frames


def _check_parameters(path: Path, h: dict) -> None:
    """Walk the parameter section (record chain) and refuse what does not fit its blocks.

    Layout (C3D user guide): byte 2 of the section = number of 512-byte blocks;
    records from byte 4: name length (int8, negative = locked), group id (int8,
    negative = a group), name, int16 offset to the next record (0 = last); a
    parameter then has its type (-1 char, 1 byte, 2 int16, 4 float), the number
    of dimensions (at most 7), the dimensions (uint8 each), the data and its
    description, all before the next record.
    """
    start = (h["param_block"] - 1) * 512
    with open(path, "rb") as fh:
        fh.seek(start)
        sec = fh.read(512)
        n_blocks = sec[2] if len(sec) > 2 else 0
        end = start + n_blocks * 512
        if n_blocks == 0 or end > h["size"] or h["data_start"] - 1 < h["param_block"] - 1 + n_blocks \
                and h["n_points"] + h["analog_per_frame"] > 0:
            raise FormatError(path, f"the parameter section ({n_blocks} blocks from block "
                                    f"{h['param_block']}) does not fit the file or overlaps the data")
        sec += fh.read(n_blocks * 512 - len(sec))
    order, pos, n = h["order"], 4, 0
    while pos + 2 <= len(sec) and n < 10000:
        n_chars = abs(struct.unpack_from("b", sec, pos)[0])
        group = struct.unpack_from("b", sec, pos + 1)[0]
        if n_chars == 0:
            return
        here = pos + 2 + n_chars
        if here + 2 > len(sec):
            break
        step, = struct.unpack_from(order + "h", sec, here)
        if step == 0:
            return
        if group > 0:  # a parameter: its data must fit before the next record
            if here + 4 > len(sec):
                break
            kind, n_dims = struct.unpack_from("bB", sec, here + 2)
            dims = sec[here + 4: here + 4 + n_dims]
            size = abs(kind) * int(np.prod(list(dims), dtype=np.int64)) if n_dims else abs(kind)
            if kind not in (-1, 1, 2, 4) or n_dims > 7 or len(dims) != n_dims \
                    or 4 + n_dims + size + 1 > step or here + 4 + n_dims + size > len(sec):
                raise FormatError(path, f"parameter record {n + 1} (type {kind}, dimensions "
                                        f"{list(dims[:8])}{'...' if n_dims > 8 else ''}) does not "
                                        "fit the parameter section")
        if step < 0 or here + step > len(sec):
            break
        pos, n = here + step, n + 1
    raise FormatError(path, f"the parameter section's record {n + 1} points outside the section")


def _param(c, group: str, name: str, default=None):
    try:
        return c["parameters"][group][name]["value"]
    except KeyError:
        return default


def _frame_field(c, name: str):
    words = _param(c, "TRIAL", name)
    if words is not None and len(words) >= 2:
        return (int(words[0]) & 0xFFFF) + ((int(words[1]) & 0xFFFF) << 16)
    return None


def _texts(path, values, field: str) -> list[str]:
    out = []
    for i, v in enumerate(values):
        s = str(v).strip()
        try:
            s.encode("utf-8")
        except UnicodeEncodeError:
            raise FormatError(path, f"entry {i + 1} is not valid text ({s.encode('utf-8', 'replace')[:40]!r})",
                              column=field) from None
        out.append(s)
    return out


def _parse_c3d(path) -> dict:
    """(child process) The parts of a C3D file pop3d uses, parsed by ezc3d, as plain arrays."""
    import ezc3d  # deferred: the parse runs in a guarded child (pop3d.guard)

    try:
        c = ezc3d.c3d(str(path))
    except (RuntimeError, ValueError, IndexError, OSError, MemoryError) as exc:
        raise FormatError(path, f"cannot read this C3D file ({exc}); it may be corrupt or truncated") from None
    frames_param = _param(c, "POINT", "FRAMES", [0])
    out = {"rate": float(c["header"]["points"]["frame_rate"]),
           "labels": _texts(path, _param(c, "POINT", "LABELS", []), "POINT:LABELS"),
           "units": _texts(path, _param(c, "POINT", "UNITS", []), "POINT:UNITS"),
           "points": np.asarray(c["data"]["points"], dtype=np.float64),
           "residuals": None, "start": _frame_field(c, "ACTUAL_START_FIELD"),
           "first0": int(c["header"]["points"]["first_frame"]),
           "frames_param": int(frames_param[0]) if len(frames_param) else 0,
           "rotations": None, "rotation_labels": []}
    resid = c["data"]["meta_points"].get("residuals")
    if resid is not None and np.size(resid):
        out["residuals"] = np.asarray(resid, dtype=np.float64)
    rot = np.asarray(c["data"].get("rotations", np.zeros((4, 4, 0, 0))), dtype=np.float64)
    if rot.ndim == 4 and rot.shape[2] > 0:
        out["rotations"] = rot
        out["rotation_labels"] = _texts(path, _param(c, "ROTATION", "LABELS", []), "ROTATION:LABELS")
    return out


def read_c3d(path: str | Path) -> MocapData:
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
        Corrupt or truncated file, missing rate, unknown units, labels that
        are not text, a crash of the parser.
    """
    path = Path(path)
    header = read_c3d_header(path)
    _check_size(path, header)
    _check_parameters(path, header)
    d = guarded(_parse_c3d, path, what="C3D file")
    n_frames = _check_size(path, header, d["frames_param"])
    rate = d["rate"]
    if not np.isfinite(rate) or rate <= 0:
        raise FormatError(path, f"POINT:RATE is {rate:g} Hz; the file gives no valid point rate")
    labels, data = d["labels"], d["points"]  # (4, M, T)
    if data.ndim != 3 or data.shape[1] != len(labels):
        raise FormatError(path, f"POINT:LABELS has {len(labels)} names but the data hold "
                                f"{data.shape[1] if data.ndim == 3 else 0} points")
    if data.shape[2] < n_frames:
        raise FormatError(path, f"the header announces {n_frames} frames, the parser found {data.shape[2]}")
    units = d["units"] or ["mm"]
    if units[0] not in UNIT_TO_MM:
        raise FormatError(path, f"unknown POINT:UNITS {units[0]!r} (expected mm, cm or m)")
    points = np.moveaxis(data[:3], 0, -1).transpose(1, 0, 2) * UNIT_TO_MM[units[0]]  # (T, M, 3)
    if d["residuals"] is not None and d["residuals"].shape[1:] == data.shape[1:]:
        points[d["residuals"][0].T < 0] = np.nan
    first = d["start"] if d["start"] is not None else d["first0"] + 1
    frames = first + np.arange(points.shape[0], dtype=np.int64)
    extra = {"units": units[0]}
    if d["rotations"] is not None:
        extra["rotations"] = np.moveaxis(d["rotations"], (0, 1), (2, 3)).transpose(1, 0, 2, 3)
        extra["rotation_labels"] = d["rotation_labels"]
    return MocapData(labels, points, frames, rate, source=str(path), extra=extra)


def _int16_words(value: int) -> list[int]:
    """A frame number as C3D's two 16-bit words, stored as signed int16 (as Vicon writes them)."""
    lo, hi = value & 0xFFFF, (value >> 16) & 0xFFFF
    return [lo - 0x10000 if lo >= 0x8000 else lo, hi - 0x10000 if hi >= 0x8000 else hi]


def write_c3d(path: str | Path, mocap: MocapData) -> Path:
    """Write ``mocap`` as a C3D file (mm, residual -1 for missing samples).

    ``TRIAL:ACTUAL_START_FIELD`` and ``ACTUAL_END_FIELD`` hold the first and last
    frame as two int16 words, as Vicon writes them, so ezc3d and the ``c3d``
    package both read the file.

    Parameters
    ----------
    path : str or Path
    mocap : MocapData
    """
    import ezc3d  # deferred: only to write a C3D file
    from ezc3d import ezc3d as swig

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(mocap.rate)]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(mocap.labels)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    t, m = mocap.points.shape[:2]
    pts = np.ones((4, m, t))
    pts[:3] = mocap.points.transpose(2, 1, 0)
    missing = ~np.isfinite(pts[:3]).all(axis=0)             # (M, T)
    pts[:3, missing] = 0.0                                  # as Vicon writes a gap: zeros, residual -1
    c["data"]["points"] = pts
    c["data"]["meta_points"] = {"residuals": np.where(missing, -1.0, 0.0)[None],
                                "camera_masks": np.zeros((7, m, t), dtype=bool)}
    first = int(mocap.first_frame)
    c["header"]["points"]["first_frame"] = max(first - 1, 0) if first < 65535 else 0
    last = first + t - 1
    for name, value in (("ACTUAL_START_FIELD", first), ("ACTUAL_END_FIELD", last)):
        param = swig.Parameter(name)
        param.set(swig.VecInt(_int16_words(value)), [2])   # INT (int16), not FLOAT
        c._storage["parameters"].add_parameter("TRIAL", param)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.ezc3d.c3d")
    c.write(str(tmp))
    with atomic_write(path, "wb") as fh:
        fh.write(tmp.read_bytes())
    tmp.unlink()
    return path
