"""Side files of the annotation pipeline (``POP3DAP_Data/Data/``).

* ``Raw3DTrackingData.csv``: ``Frame`` (the Vicon frame number) then
  ``<bird>_<marker>_x/_y/_z`` in world mm, 100 Hz, empty = not seen. Other columns
  (e.g. a sync object) are kept as further markers.
* ``<bird>.mp``: marker template in the rigid body's own frame, mm; text lines
  ``name=value``, three per marker (``452_0107_hd1_x=12.3``).
* ``<bird>.customFeatures.txt``: keypoint template, lines ``<bird>_<kp>=x,y,z``
  in the frame of the body named by the keypoint's prefix, mm.

Unlike the reference parser, a malformed line raises an error naming the line
instead of silently returning an empty template.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..errors import FormatError
from ..mocap import MocapData, check_frame_order
from ..names import check_name
from .csvtable import read_table, write_table
from .layout import mocap_data_dir

__all__ = ["read_raw_tracking", "read_raw_tracking_labels", "write_raw_tracking", "read_marker_template",
           "write_marker_template", "read_custom_features", "write_custom_features",
           "raw_tracking_path", "marker_template_path"]


def raw_tracking_path(seq_dir: str | Path) -> Path:
    """``<seq>/POP3DAP_Data/Data/Raw3DTrackingData.csv``."""
    return mocap_data_dir(seq_dir) / "Raw3DTrackingData.csv"


def marker_template_path(seq_dir, bird: str) -> Path:
    """``<seq>/POP3DAP_Data/Data/<bird>.mp``."""
    return mocap_data_dir(seq_dir) / f"{bird}.mp"


def read_raw_tracking(path: str | Path, rate: float = 100.0, rows=None) -> MocapData:
    """Read ``Raw3DTrackingData.csv`` into :class:`~pop3d.mocap.MocapData`.

    Columns after ``Frame`` must come in ``_x, _y, _z`` triplets of one marker.
    ``rows``: only these data rows (0-based, increasing; see :func:`pop3d.io.csvtable.read_table`).
    """
    path = Path(path)
    frame_col = _frame_column(path)
    tab = read_table(path, frame_column=frame_col, rows=rows)
    labels = _marker_labels(path, tab.columns)
    check_frame_order(tab.frames, path, first_line=2, column=frame_col)
    pts = tab.values.reshape(len(tab.frames), len(labels), 3)
    return MocapData(labels, pts, tab.frames, rate, str(path))


def read_raw_tracking_labels(path: str | Path) -> list[str]:
    """The marker labels (``<bird>_<marker>``) of a ``Raw3DTrackingData.csv``, from its header only."""
    path = Path(path)
    frame_col = _frame_column(path)
    with path.open("rb") as fh:
        header = fh.readline(1 << 24).decode("utf-8", "replace").lstrip("\ufeff").strip().split(",")
    return _marker_labels(path, [c for c in header if c not in (frame_col, "")])


def _frame_column(path: Path) -> str:
    if not path.exists():
        raise FormatError(path, "file not found")
    with path.open("rb") as fh:
        header = fh.readline(1 << 20).decode("utf-8", "replace").lstrip("\ufeff").strip().split(",")
    frame_col = "Frame" if "Frame" in header else ("frame" if "frame" in header else None)
    if frame_col is None:
        raise FormatError(path, "no 'Frame' column", line=1)
    return frame_col


def _marker_labels(path: Path, cols) -> list[str]:
    """Labels of the ``_x, _y, _z`` column triplets (after ``Frame``)."""
    if len(cols) % 3:
        raise FormatError(path, f"{len(cols)} marker columns is not a multiple of 3", line=1)
    labels = []
    for j in range(0, len(cols), 3):
        trip = cols[j:j + 3]
        base = trip[0][:-2]
        if [c[-2:] for c in trip] != ["_x", "_y", "_z"] or any(c[:-2] != base for c in trip):
            raise FormatError(path, f"columns {trip} are not one marker's _x,_y,_z", line=1,
                              column=trip[0])
        labels.append(check_name(base, "mo-cap label", path, line=1, column=trip[0]))
    return labels


def write_raw_tracking(path: str | Path, mocap: MocapData, files=None) -> Path:
    """Write ``Raw3DTrackingData.csv`` (``Frame`` first, no index column).

    With ``files`` (a :class:`pop3d.atomic.FileSet`) the file is staged in that set
    and appears together with the set's other files.
    """
    for lab in mocap.labels:
        check_name(lab, "mo-cap label", path)
    cols = [f"{lab}_{c}" for lab in mocap.labels for c in "xyz"]
    return write_table(path, mocap.frames, cols, mocap.points.reshape(mocap.n_frames, -1),
                       "%.4f", index=False, frame_column="Frame", files=files)


def _write_lines(path, lines: list[str], files) -> Path:
    text = "\n".join(lines) + "\n"
    if files is not None:
        return files.write_text(path, text)
    return write_text(path, text)


_LINE = re.compile(r"^\s*([^=\s]+)\s*=\s*(.+?)\s*$")


def read_marker_template(path: str | Path, markers=None) -> dict[str, np.ndarray]:
    """Read a ``.mp`` marker template.

    Parameters
    ----------
    markers : sequence of str, optional
        Marker names to collect (``hd1``...): each must match exactly three lines
        (the reference rule), taken in file order as x, y, z. Default: group lines
        by their name without the trailing ``_x/_y/_z``.

    Returns
    -------
    dict
        Marker name (without bird prefix) -> (3,) float64, body frame mm.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "marker template not found")
    entries = []
    for i, line in enumerate(_text_lines(path), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = _LINE.match(line)
        if not m:
            raise FormatError(path, f"expected 'name=value', got {line!r}", line=i)
        entries.append((m.group(1), _number(path, m.group(2), i), i))
    out: dict[str, np.ndarray] = {}
    if markers is not None:
        for mk in markers:
            tok = re.compile(r"(^|_)" + re.escape(mk) + r"(_|$)")
            vals = [v for n, v, _ in entries if tok.search(n)]
            if len(vals) != 3:
                raise FormatError(path, f"marker {mk!r} has {len(vals)} coordinate lines, expected 3")
            out[mk] = np.array(vals)
        return out
    groups: dict[str, dict[str, float]] = {}
    for n, v, i in entries:
        if n[-2:] not in ("_x", "_y", "_z"):
            raise FormatError(path, f"name {n!r} does not end in _x, _y or _z", line=i)
        groups.setdefault(n[:-2], {})[n[-1]] = v
    for base, g in groups.items():
        if set(g) != {"x", "y", "z"}:
            raise FormatError(path, f"marker {base!r} lacks some of x, y, z")
        out[base.rsplit("_", 1)[-1] if "_" in base else base] = np.array([g["x"], g["y"], g["z"]])
    return out


def _text_lines(path: Path) -> list[str]:
    """Lines of a UTF-8 text file, split at ``\n`` only (a ``\u2028`` or form feed stays
    inside its line instead of silently splitting it)."""
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text ({exc.reason})") from None
    except IsADirectoryError:
        raise FormatError(path, "is a folder, not a text file") from None
    if "\0" in text:
        raise FormatError(path, "contains a NUL byte", line=text.count("\n", 0, text.index("\0")) + 1)
    return [ln.rstrip("\r") for ln in text.split("\n")]


def _number(path: Path, text: str, line: int) -> float:
    """A finite float written in ``text``, else FormatError naming the line."""
    try:
        value = float(text)
    except ValueError:
        raise FormatError(path, f"value {text.strip()[:40]!r} is not a number", line=line) from None
    if not np.isfinite(value):
        raise FormatError(path, f"value {text.strip()[:40]!r} is not a finite number", line=line)
    return value


def write_marker_template(path: str | Path, bird: str, markers: dict, files=None) -> Path:
    """Write a ``.mp`` template: ``<bird>_<marker>_<c>=value`` lines, body frame mm.

    ``bird`` must be a safe name (it names the file); ``files`` stages it in a FileSet.
    """
    check_name(bird, "bird", path)
    lines = [f"{bird}_{name}_{c}={float(v)!r}" for name, xyz in markers.items()
             for c, v in zip("xyz", np.asarray(xyz, dtype=float))]
    return _write_lines(path, lines, files)


def read_custom_features(path: str | Path, bird: str | None = None) -> dict[str, np.ndarray]:
    """Read ``<bird>.customFeatures.txt``.

    Returns
    -------
    dict
        Keypoint name without the bird prefix (``hd_beak``) -> (3,) float64 mm in
        its body's frame. With ``bird`` given, lines of other birds are skipped.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "keypoint template not found")
    out: dict[str, np.ndarray] = {}
    for i, line in enumerate(_text_lines(path), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if line.count("=") != 1:
            raise FormatError(path, f"expected '<bird>_<keypoint>=x,y,z', got {line!r}", line=i)
        name, vals = (s.strip() for s in line.split("="))
        parts = vals.split(",")
        xyz = np.array([_number(path, p, i) for p in parts])
        if xyz.size != 3:
            raise FormatError(path, f"expected 3 coordinates, got {xyz.size}", line=i)
        check_name(name, "keypoint", path, line=i)
        if name in out or (bird is not None and name.startswith(bird + "_")
                           and name[len(bird) + 1:] in out):
            raise FormatError(path, f"keypoint {name!r} is defined twice", line=i)
        if bird is not None:
            if not name.startswith(bird + "_"):
                continue
            name = name[len(bird) + 1:]
        out[name] = xyz
    return out


def write_custom_features(path: str | Path, bird: str, keypoints: dict, files=None) -> Path:
    """Write a keypoint template in the reference format (``<bird>_<kp>=x,y,z``).

    ``bird`` must be a safe name (it names the file); ``files`` stages it in a FileSet.
    """
    check_name(bird, "bird", path)
    lines = [f"{bird}_{name}=" + ",".join(repr(float(v)) for v in np.asarray(xyz, dtype=float))
             for name, xyz in keypoints.items()]
    return _write_lines(path, lines, files)
