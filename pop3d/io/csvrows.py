"""Picking whole data rows out of a CSV's bytes, so that only those are parsed.

A step that needs a few rows of a large table (``pop3d qa`` needs the mo-cap rows
the video frames use, about a third of ``Raw3DTrackingData.csv``) still reads and
checks the whole text, but hands pandas only the header and the wanted lines: the
parse, most of a read's cost, shrinks with them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import FormatError

if TYPE_CHECKING:
    from .csvtable import Table

__all__ = ["countable_by_lines", "pick_lines", "read_rows"]


def line_ends(raw: bytes, block: int = 1 << 24) -> np.ndarray:
    """(L,) int64 positions of every ``\\n`` in ``raw``, found ``block`` bytes at a time."""
    data = np.frombuffer(raw, np.uint8)
    parts = [np.flatnonzero(data[s:s + block] == 10) + s for s in range(0, len(data), block)]
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


def countable_by_lines(raw: bytes) -> bool:
    """True when every line of CSV bytes is one record: no quotes, carriage returns or blank
    lines, and a final newline (so a row's number is the count of newlines before it)."""
    return raw.endswith(b"\n") and b'"' not in raw and b"\r" not in raw and b"\n\n" not in raw


def pick_lines(raw: bytes, rows) -> bytes | None:
    """The header line and data rows ``rows`` (0-based, increasing; past the end left out) of CSV bytes.

    Returns None when the text is not plain enough to count rows by lines (quotes,
    carriage returns, blank lines, no final newline): the caller then parses it all.
    """
    if not countable_by_lines(raw):
        return None
    rows = np.asarray(rows, np.int64)
    if rows.size and (rows[0] < 0 or np.any(np.diff(rows) <= 0)):
        raise ValueError("rows must be increasing and non-negative")
    ends = line_ends(raw)
    rows = rows[rows < len(ends) - 1]
    starts = (ends[rows] + 1).tolist()
    stops = (ends[rows + 1] + 1).tolist()
    return raw[:ends[0] + 1] + b"".join([raw[a:b] for a, b in zip(starts, stops)])


def read_rows(path: Path, raw: bytes, rows, required_frame: bool, frame_column: str) -> Table:
    """:func:`~.csvtable.read_table` of the checked text ``raw`` restricted to data rows ``rows``.

    Only the picked lines are parsed; text that cannot be counted by lines, or an error in
    those lines, goes to the whole file's read (its message names the file's own line).
    """
    from .csvtable import Table, _parse_table, read_table

    picked = pick_lines(raw, rows)
    if picked is not None:
        try:
            frames, keep, values = _parse_table(path, picked, picked.count(b"\n") + 1, required_frame,
                                                frame_column)
            return Table(path, frames, keep, values, [])
        except FormatError:
            pass  # the whole file's read names the line
    tab = read_table(path, required_frame, frame_column)
    take = np.asarray(rows, np.int64)
    take = take[take < len(tab.frames)]
    return Table(path, tab.frames[take], tab.columns, tab.values[take], [])
