"""Vicon Nexus CSV export reader.

A Nexus CSV export holds one or more sections (``Devices``, ``Joints``,
``Model Outputs``, ``Segments``, ``Trajectories``), each laid out as::

    Trajectories                    <- section name
    100                             <- rate, Hz
    ,,Subject:Marker1,,,Subject:Marker2,,,
    Frame,Sub Frame,X,Y,Z,X,Y,Z
    ,,mm,mm,mm,mm,mm,mm             <- units (optional)
    1,0,12.5,-3.0,44.1,,,           <- data; an empty cell = marker not seen
    (blank line ends the section)

Only the ``Trajectories`` section is read. Lines made only of commas before it
are skipped, and so are the other sections (whose rates may differ, e.g. a
1000 Hz ``Devices`` section). Frame numbers are kept as written (Vicon counts
from 1 at the trial start); coordinates are converted to mm.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from pop3d.atomic import atomic_write
from pop3d.errors import FormatError
from pop3d.io.csvtable import MAX_FRAME
from pop3d.mocap import MocapData, check_frame_order
from pop3d.names import check_name

__all__ = ["read_vicon_csv", "write_vicon_csv", "UNIT_TO_MM"]

UNIT_TO_MM = {"mm": 1.0, "m": 1000.0, "cm": 10.0}


def _blank(row: list[str]) -> bool:
    return all(not c.strip() for c in row)


class _Rows:
    """Lines of a CSV file, split into cells only when looked at (files reach 100+ MB).

    Lines end at ``\n`` (and a ``\r`` before it) only: ``str.splitlines`` would also
    split at ``\u2028``, form feeds and other separators and silently cut a data row.
    """
    def __init__(self, text: str, path=None):
        self.lines = [ln[:-1] if ln.endswith("\r") else ln for ln in text.split("\n")]
        if self.lines and not self.lines[-1]:
            self.lines.pop()
        self.path = path

    def __len__(self) -> int:
        return len(self.lines)

    def __getitem__(self, i: int) -> list[str]:
        try:
            return next(csv.reader([self.lines[i]]), [])
        except csv.Error as exc:
            raise FormatError(self.path, f"not a valid CSV line: {exc}", line=i + 1) from None

    def head(self, i: int) -> tuple[str, bool]:
        """First cell (stripped) and whether the rest of the line is empty."""
        first, _, rest = self.lines[i].partition(",")
        return first.strip(), not rest.strip(", \t")

    def blank(self, i: int) -> bool:
        return not self.lines[i].strip(", \t")


def _find_sections(rows: _Rows) -> dict[str, int]:
    """Section name -> row index, for rows holding one word followed by a rate row."""
    found: dict = {}
    for i in range(len(rows) - 1):
        first, alone = rows.head(i)
        if first and alone and not _is_number(first):
            nxt, nxt_alone = rows.head(i + 1)
            if _is_number(nxt) or (nxt and nxt_alone):
                found.setdefault(first, i)
    return found


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_vicon_csv(path: str | Path, rate: float | None = None) -> MocapData:
    """Read the ``Trajectories`` section of a Vicon Nexus CSV export.

    Parameters
    ----------
    path : str or Path
    rate : float, optional
        Expected rate (Hz); a different rate in the file raises FormatError.

    Returns
    -------
    MocapData
        ``labels`` (M,) as written (``Subject:Marker``), ``points`` (T, M, 3)
        float64 mm with NaN for empty cells, ``frames`` (T,) the file's own
        frame numbers, ``rate`` Hz.

    Raises
    ------
    FormatError
        Naming the file and line: no Trajectories section, bad rate, bad header,
        non-numeric cells, frames not increasing, unknown units.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    if "\0" in text:
        raise FormatError(path, "contains a NUL byte (not a text file)",
                          line=text.count("\n", 0, text.index("\0")) + 1)
    rows = _Rows(text, path)
    sections = _find_sections(rows)
    if "Trajectories" not in sections:
        have = ", ".join(sections) or "none"
        raise FormatError(path, f"no 'Trajectories' section (sections found: {have}); "
                                "export the trajectories from Nexus as CSV")
    i = sections["Trajectories"]
    file_rate = _parse_rate(path, rows, i + 1)
    if rate is not None and abs(file_rate - rate) > 1e-6 * rate:
        raise FormatError(path, f"Trajectories rate is {file_rate:g} Hz, expected {rate:g} Hz", line=i + 2)
    labels, cols, hdr = _parse_header(path, rows, i + 2)
    start, scale = _parse_units(path, rows, hdr + 1, cols)
    end = start
    while end < len(rows) and not rows.blank(end):
        end += 1
    if end == start:
        raise FormatError(path, "the Trajectories section has no data rows", line=start + 1)
    _check_section_end(path, rows, end, sections)
    frames, points = _parse_data(path, rows, start, end, cols)
    return MocapData(labels, points * scale, frames, file_rate, source=str(path),
                     extra={"sections": list(sections)})


def _check_section_end(path, rows, end: int, sections: dict) -> None:
    """A blank line ends the data only if what follows is another section (or nothing).

    Data rows after a blank line (a frame number first) mean the blank line is damage
    inside the data: refuse rather than silently drop the rest of the trajectories.
    """
    nxt = end
    while nxt < len(rows) and rows.blank(nxt):
        nxt += 1
    if nxt >= len(rows) or nxt in sections.values():
        return
    first, _ = rows.head(nxt)
    if _is_number(first):
        raise FormatError(path, f"blank line inside the Trajectories data (data continues at line "
                                f"{nxt + 1}); remove it or re-export", line=end + 1)


def _check_label(path, label: str, line: int, column: int) -> str:
    """A marker label becomes bird and file names: ``Subject:Marker`` parts must be safe names.

    Vicon's unlabelled trajectories (``*12``) are kept: they never name a bird.
    """
    if label.startswith("*") and label[1:].isdigit():
        return label
    parts = label.split(":")
    if len(parts) > 2:
        raise FormatError(path, f"mo-cap label {label!r} has more than one ':'", line=line,
                          column=column)
    for part in parts:
        check_name(part, "mo-cap label", path, line=line, column=column)
    return label


def _parse_rate(path, rows, i) -> float:
    cell = rows[i][0].strip() if i < len(rows) and rows[i] else ""
    try:
        value = float(cell)
    except ValueError:
        raise FormatError(path, f"expected the Trajectories rate (Hz) here, found {cell!r}", line=i + 1) from None
    if not np.isfinite(value) or value <= 0:
        raise FormatError(path, f"Trajectories rate must be positive, found {cell!r}", line=i + 1)
    return value


def _parse_header(path, rows, i):
    """Return labels, the X column of each label, and the row index of ``Frame,Sub Frame``."""
    while i < len(rows) and _blank(rows[i]):
        i += 1
    if i + 1 >= len(rows):
        raise FormatError(path, "Trajectories section ends before its header", line=i + 1)
    names, axes = rows[i], [c.strip() for c in rows[i + 1]]
    if len(axes) < 2 or axes[0] != "Frame" or axes[1].replace(" ", "").lower() != "subframe":
        raise FormatError(path, f"expected 'Frame,Sub Frame,X,Y,Z,...', found {','.join(axes[:5])!r}", line=i + 2)
    labels, cols = [], []
    for j, name in enumerate(names):
        name = name.strip()
        if not name:
            continue
        if axes[j:j + 3] != ["X", "Y", "Z"]:
            raise FormatError(path, f"marker {name!r} is not followed by X,Y,Z columns", line=i + 2, column=j + 1)
        labels.append(_check_label(path, name, i + 1, j + 1))
        cols.append(j)
    if len(set(labels)) != len(labels):
        dup = next(lab for lab in labels if labels.count(lab) > 1)
        raise FormatError(path, f"marker {dup!r} appears twice in the header", line=i + 1)
    if not labels:
        raise FormatError(path, "no marker names in the Trajectories header", line=i + 1)
    return labels, np.asarray(cols), i + 1


def _parse_units(path, rows, i, cols):
    """Skip the units row if present; return (first data row, scale to mm)."""
    if i < len(rows) and rows[i] and not rows[i][0].strip() and not _blank(rows[i]):
        unit = rows[i][cols[0]].strip() if cols[0] < len(rows[i]) else ""
        if unit not in UNIT_TO_MM:
            raise FormatError(path, f"unknown unit {unit!r} (expected mm, cm or m)", line=i + 1, column=cols[0] + 1)
        return i + 1, UNIT_TO_MM[unit]
    return i, 1.0


def _parse_data(path, rows, start, end, cols):
    import pandas as pd  # deferred: +0.45 s, only for the CSV writer

    keep = np.concatenate([[0, 1], (cols[:, None] + np.arange(3)).ravel()])
    body = "\n".join(rows.lines[start:end])
    names = list(range(int(keep.max()) + 1))
    try:
        df = pd.read_csv(io.StringIO(body), header=None, names=names, usecols=list(keep),
                         dtype=np.float64, skipinitialspace=True, index_col=False)
    except (ValueError, OverflowError):
        line, col, cell = _first_bad_cell(rows, start, end, keep)
        raise FormatError(path, f"not a number: {cell!r}", line=line, column=col) from None
    values = df[list(keep)].to_numpy(dtype=np.float64) if len(df) else np.empty((0, keep.size))
    if np.isnan(values[:, 0]).any():
        raise FormatError(path, "empty Frame cell", line=start + int(np.argmax(np.isnan(values[:, 0]))) + 1,
                          column="Frame")
    f = values[:, 0]
    bad = (f != np.round(f)) | (f < 0) | (f > MAX_FRAME)
    if bad.any():
        k = int(np.argmax(bad))
        raise FormatError(path, f"frame number {f[k]:g} is not an integer in 0..{MAX_FRAME}",
                          line=start + k + 1, column="Frame")
    if np.isinf(values).any():
        k, j = (int(v[0]) for v in np.nonzero(np.isinf(values)))
        raise FormatError(path, "infinite value", line=start + k + 1, column=int(keep[j]) + 1)
    frames = f.astype(np.int64)
    subframe = np.nan_to_num(values[:, 1])
    if np.any(subframe != 0):  # sub-frames: keep the frame samples only
        values, frames = values[subframe == 0], frames[subframe == 0]
    check_frame_order(frames, path, first_line=start + 1)
    return frames, values[:, 2:].reshape(len(frames), len(cols), 3)


def _first_bad_cell(rows, start, end, keep):
    """(line, column, cell) of the first non-numeric cell, 1-based."""
    for r in range(start, end):
        for j in keep:
            cell = rows[r][j].strip() if j < len(rows[r]) else ""
            if cell and not _is_number(cell):
                return r + 1, int(j) + 1, cell
    return start + 1, 1, ""


def write_vicon_csv(path: str | Path, mocap: MocapData, extra_sections: bool = False) -> Path:
    """Write ``mocap`` as a Nexus-style CSV (Trajectories section, mm).

    Parameters
    ----------
    path : str or Path
    mocap : MocapData
    extra_sections : bool
        Also write a small ``Devices`` section before it (for tests of readers).
    """
    m = len(mocap.labels)
    with atomic_write(path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        if extra_sections:
            w.writerows([["Devices"], ["1000"], ["", "", "Force Plate"], ["Frame", "Sub Frame", "Fx"],
                         ["", "", "N"], ["1", "0", "0.5"], []])
        w.writerow(["Trajectories"])
        w.writerow([f"{mocap.rate:g}"])
        w.writerow(["", ""] + [c for lab in mocap.labels for c in (lab, "", "")])
        w.writerow(["Frame", "Sub Frame"] + ["X", "Y", "Z"] * m)
        w.writerow(["", ""] + ["mm"] * (3 * m))
        flat = mocap.points.reshape(len(mocap.frames), -1)
        for f, row in zip(mocap.frames, flat):
            w.writerow([str(int(f)), "0"] + ["" if np.isnan(v) else repr(float(v)) for v in row])
    return Path(path)
