"""Parsing a large plain CSV in parts, one thread each.

pandas' C tokenizer and float conversion release the GIL for most of their work,
so the two halves of a 287 MB ``Raw3DTrackingData.csv`` (120,000 mo-cap frames x
80 markers) parse in 1.8 s on two threads instead of 2.5 s on one. Each part is cut
at a line end and starts at a row number counted from the newlines before it, which
holds for plain text only (no quotes, carriage returns or blank lines, a final newline:
as :func:`pop3d.io.csvrows.pick_lines` requires); other text goes the sequential way.
The values, and the first error in the file's order, are those of the sequential parse.
"""

from __future__ import annotations

import io
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import FormatError

__all__ = ["parse_in_parts", "SPLIT_BYTES", "PARTS"]

#: tables at least this large are parsed in parts
SPLIT_BYTES = 32 << 20
#: parts (threads) per table
PARTS = 2


class _Slice(io.RawIOBase):
    """``raw[start:end]`` as a readable stream, without a copy."""

    def __init__(self, raw: bytes, start: int, end: int):
        self._view = memoryview(raw)[start:end]
        self._pos = 0

    def readable(self) -> bool:
        return True

    def readinto(self, buf) -> int:
        n = min(len(buf), len(self._view) - self._pos)
        buf[:n] = self._view[self._pos:self._pos + n]
        self._pos += n
        return n


def _cuts(raw: bytes) -> list[int]:
    """Byte offsets ``[first data line, ..., len(raw)]`` cutting the data lines into :data:`PARTS` parts."""
    head = raw.index(b"\n") + 1
    size = len(raw) - head
    inner = {raw.find(b"\n", head + size * i // PARTS) + 1 for i in range(1, PARTS)}  # long lines: fewer cuts
    return [head] + sorted(c for c in inner if head < c < len(raw)) + [len(raw)]


def parse_in_parts(path: Path, raw: bytes, required_frame: bool, frame_column: str, chunk_rows: int):
    """(frames (N,) int64, column names, values (N, K) float64) of checked CSV bytes, or None when
    ``raw`` is smaller than :data:`SPLIT_BYTES` or not plain text (the caller parses it in one go).

    Raises
    ------
    FormatError
        As :func:`pop3d.io.csvtable.read_table` (the first problem in the file's order).
    """
    from .csvtable import _chunk_values, _one_line

    if len(raw) < SPLIT_BYTES or not raw.endswith(b"\n") or b'"' in raw or b"\r" in raw or b"\n\n" in raw:
        return None
    cuts = _cuts(raw)
    first = [0]
    for a, b in zip(cuts[:-1], cuts[1:]):
        first.append(first[-1] + raw.count(b"\n", a, b))
    names = list(pd.read_csv(io.BytesIO(raw[:cuts[0]]), nrows=0, encoding="utf-8").columns)
    keep = [c for c in names if str(c).strip() and not str(c).startswith("Unnamed")]
    if frame_column not in keep and required_frame:
        raise FormatError(path, f"no {frame_column!r} column (header must be ',{frame_column},<columns>...')",
                          line=1)
    frames = np.empty(first[-1], np.int64)
    values = np.empty((first[-1], len([c for c in keep if c != frame_column])), np.float64)

    def part(i: int) -> int:
        offset = first[i]
        if cuts[i] == cuts[i + 1]:  # a header and no rows
            return 0
        stream = io.BufferedReader(_Slice(raw, cuts[i], cuts[i + 1]), 1 << 20)
        try:
            with pd.read_csv(stream, header=None, names=names, low_memory=False, encoding="utf-8",
                             chunksize=chunk_rows, compression=None) as chunks:
                for df in chunks:
                    end = offset + len(df)
                    frames[offset:end], values[offset:end] = _chunk_values(path, df, keep, frame_column, offset)
                    offset = end
        except (ValueError, OverflowError, UnicodeDecodeError) as exc:  # ParserError, EmptyDataError
            if isinstance(exc, FormatError):
                raise
            raise FormatError(path, f"cannot parse CSV: {_one_line(exc)}") from None
        return offset - first[i]

    with ThreadPoolExecutor(len(cuts) - 1) as pool:
        jobs = [pool.submit(part, i) for i in range(len(cuts) - 1)]
        rows = [job.result() for job in jobs]  # in order: an earlier part's error first
    if rows != list(np.diff(first)):  # a line pandas did not take as one row: parse it in one go
        return None
    return frames, [str(c) for c in keep if c != frame_column], values
