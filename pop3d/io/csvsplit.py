"""Parsing a large plain CSV in parts, one thread each.

pandas' C tokenizer and float conversion release the GIL for most of their work,
so the two halves of a 287 MB ``Raw3DTrackingData.csv`` (120,000 mo-cap frames x
80 markers) parse in 1.8 s on two threads instead of 2.5 s on one. Each part is cut
at a line end and starts at a row number counted from the newlines before it, which
holds for plain text only (:func:`pop3d.io.csvrows.countable_by_lines`, as
:func:`pop3d.io.csvrows.pick_lines` requires); other text goes the sequential way.
The values, and the first error in the file's order, are those of the sequential parse.
The checked bytes are held while the parts are parsed (0.29 GB for that file; the one-pass
read frees them and lets pandas read the file again).
"""

from __future__ import annotations

import io
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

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


def parse_in_parts(path: Path, raw: bytes, required_frame: bool, frame_column: str):
    """(frames (N,) int64, column names, values (N, K) float64) of checked CSV bytes, or None when
    ``raw`` is smaller than :data:`SPLIT_BYTES` or not plain text (the caller parses it in one go).

    Raises
    ------
    FormatError
        As :func:`pop3d.io.csvtable.read_table` (the first problem in the file's order).
    """
    from .csvrows import countable_by_lines
    from .csvtable import _fill_chunks, _kept_columns, _parse_chunks

    if len(raw) < SPLIT_BYTES or not countable_by_lines(raw):
        return None
    cuts = _cuts(raw)
    first = [0]
    for a, b in zip(cuts[:-1], cuts[1:]):
        first.append(first[-1] + raw.count(b"\n", a, b))
    names = list(pd.read_csv(io.BytesIO(raw[:cuts[0]]), nrows=0, encoding="utf-8").columns)
    keep = _kept_columns(path, names, required_frame, frame_column)
    frames = np.empty(first[-1], np.int64)
    values = np.empty((first[-1], len([c for c in keep if c != frame_column])), np.float64)

    def part(i: int) -> int:
        if cuts[i] == cuts[i + 1]:  # a header and no rows
            return 0
        stream = io.BufferedReader(_Slice(raw, cuts[i], cuts[i + 1]), 1 << 20)
        chunks = _parse_chunks(path, stream, names)
        return _fill_chunks(path, chunks, keep, frame_column, frames, values, first[i]) - first[i]

    with ThreadPoolExecutor(len(cuts) - 1) as pool:
        jobs = [pool.submit(part, i) for i in range(len(cuts) - 1)]
        rows = [job.result() for job in jobs]  # in order: an earlier part's error first
    if rows != list(np.diff(first)):  # a line pandas did not take as one row: parse it in one go
        return None
    return frames, [str(c) for c in keep if c != frame_column], values
