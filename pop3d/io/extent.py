"""A published-layout table's length without reading its values (``read_sequence(tables="none")``).

:func:`table_extent` gives a Keypoint2D table's rows, last frame and columns from the header and
the last row (a small file) or from the first and last 64 KiB only (a large one: 2 ms for a
135 MB table on a cold disk instead of a second). Imported from :mod:`pop3d.io.csvtable` as well.
"""

from __future__ import annotations

import os

__all__ = ["table_extent", "EXTENT_SAMPLE_BYTES"]

#: table_extent reads a table of more than twice this many bytes only at its two ends
EXTENT_SAMPLE_BYTES = 1 << 16


def table_extent(path, frame_column: str = "frame"):
    """(data rows, last row's frame number, column names) of a published-layout CSV, cheaply.

    For steps that need a table's length but not its values (``read_sequence(tables="none")``).
    A file of up to 2 x :data:`EXTENT_SAMPLE_BYTES` is scanned whole: its lines are counted
    and its last row parsed. A larger one is read only at its ends (the first and the last
    64 KiB: header, first rows, last rows; 2 ms for a 135 MB table on a cold disk instead
    of a second): it is taken to hold frames 0..last, one row each, when the sampled rows
    say so (the first is frame 0, each next frame is the one before + 1, every row has the
    header's field count) and its size fits that many rows (at least one byte per field,
    at most 1.5 x the longest sampled row each). Returns None when that is not enough to
    be sure: no ``frame`` column, quotes, CR or blank lines where looked, or rows that do
    not fit (the caller then reads the table in full, with all its checks). The rows in
    between are not parsed: a step that uses their values reads the table, checking
    every line; rows missing there are not seen, and the count is the frame span
    (last + 1, which ``read_sequence`` takes as F either way). The size bound keeps an
    absurd last frame (``99999999``) from passing.
    """
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size <= 2 * EXTENT_SAMPLE_BYTES:
            return _extent_of_text(fh.read(), frame_column)
        head = fh.read(EXTENT_SAMPLE_BYTES)
        fh.seek(size - EXTENT_SAMPLE_BYTES)
        tail = fh.read()
    start = 3 if head.startswith(b"\xef\xbb\xbf") else 0
    head_end = head.find(b"\n", start)
    if head_end < 0 or any(c in part for part in (head, tail) for c in (b'"', b"\r")) or not tail.endswith(b"\n"):
        return None
    try:
        names = head[start:head_end].decode("utf-8").split(",")
    except UnicodeDecodeError:
        return None
    first = head[head_end + 1:].split(b"\n")[:-1]  # the last piece is cut short
    last = tail.split(b"\n")[1:-1]  # the first piece is cut short, the file ends with a newline
    found = [_frame_of(line, names, frame_column) for line in first + last]
    frames = [f for f in found if f is not None]
    if len(first) < 1 or len(last) < 2 or len(frames) < len(found):
        return None
    head_frames, tail_frames = frames[:len(first)], frames[len(first):]
    top = tail_frames[-1]
    if head_frames != list(range(len(first))) or tail_frames != list(range(top - len(last) + 1, top + 1)):
        return None
    longest = max(len(line) + 1 for line in first + last)
    body = size - head_end - 1
    if not len(names) * (top + 1) <= body <= 1.5 * longest * (top + 1):
        return None
    return top + 1, top, _value_columns(names, frame_column)


def _frame_of(line: bytes, names: list[str], frame_column: str) -> int | None:
    """The frame number of one data row (None: not a row of ``names``' fields with an integer frame)."""
    fields = line.split(b",")
    if frame_column not in names or len(fields) != len(names):
        return None
    try:
        return int(fields[names.index(frame_column)])
    except ValueError:
        return None


def _value_columns(names: list[str], frame_column: str) -> list[str]:
    return [c for c in names if c.strip() and not c.startswith("Unnamed") and c != frame_column]


def _extent_of_text(raw: bytes, frame_column: str):
    """:func:`table_extent` of a whole file's bytes: every line counted."""
    start = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
    if b'"' in raw or b"\r" in raw or not raw.endswith(b"\n"):
        return None
    blank = raw.find(b"\n\n", start)
    if blank >= 0 and raw[blank:].strip(b"\n"):  # a blank line before the end
        return None
    head_end = raw.find(b"\n", start)
    try:
        names = raw[start:head_end].decode("utf-8").split(",")
    except UnicodeDecodeError:
        return None
    rows = raw.count(b"\n", head_end + 1)
    if frame_column not in names or rows == 0:
        return None
    k = raw.rfind(b"\n", head_end + 1, len(raw) - 1)
    frame = _frame_of(raw[(k + 1 if k >= 0 else head_end + 1):-1], names, frame_column)
    if frame != rows - 1:
        return None
    return rows, frame, _value_columns(names, frame_column)
