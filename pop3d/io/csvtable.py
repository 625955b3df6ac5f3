"""Reading and writing the published 3D-POP CSV tables, with clear errors.

Published tables are pandas ``to_csv`` output: one or more leading index columns
(the first with an empty name; re-saved files carry ``Unnamed: 0``,
``Unnamed: 0.1``...), then ``frame`` (0-based video frame), then data columns.
Missing values are empty fields.

Errors name the file, the 1-based line and the column: wrong field counts,
non-numeric cells, a missing or non-integer ``frame`` column.
"""

from __future__ import annotations

import csv
import io
import itertools
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..atomic import atomic_write
from ..errors import FormatError
from ._fastcsv import encode_rows
from .extent import table_extent  # noqa: F401  (moved to .extent to keep this module short; still exported here)

__all__ = ["Table", "read_table", "write_table", "encode_table", "encode_blocks", "table_extent"]


@dataclass
class Table:
    """A data table read from a CSV.

    Attributes
    ----------
    path : Path
    frames : (N,) int64, the ``frame`` column.
    columns : list of str, data column names (index columns dropped).
    values : (N, len(columns)) float64, NaN = empty field.
    warnings : list of str
    """

    path: Path
    frames: np.ndarray
    columns: list[str]
    values: np.ndarray
    warnings: list[str] = field(default_factory=list)


def _check_field_counts(path: Path, raw: bytes) -> None:
    lines = io.BytesIO(raw)  # one line at a time: no list of every line of a large file
    expected = lines.readline().count(b",")
    for i, line in enumerate(lines, start=2):
        line = line.rstrip(b"\n")
        line = line.rstrip(b"\r")
        if not line:
            continue
        n = line.count(b",")
        if n != expected and b'"' not in line:
            raise FormatError(path, f"expected {expected + 1} fields, found {n + 1}", line=i)


#: Largest accepted frame number (video frames from 0, Vicon frames from 1).
MAX_FRAME = 2**31 - 1


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200]


def _check_text(path: Path, raw: bytes) -> None:
    """Refuse bytes that are not UTF-8 text or that hold NUL bytes, naming the line."""
    try:
        if not raw.isascii():  # ASCII is UTF-8: no decoded copy of a large file needed
            raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text ({exc.reason})",
                          line=raw.count(b"\n", 0, exc.start) + 1) from None
    nul = raw.find(b"\0")
    if nul >= 0:
        raise FormatError(path, "contains a NUL byte", line=raw.count(b"\n", 0, nul) + 1)


def _check_header(path: Path, raw: bytes) -> None:
    """Column names must be unique (pandas would silently rename a repeated ``a`` to ``a.1``)."""
    end = raw.find(b"\n")
    first = (raw if end < 0 else raw[:end]).rstrip(b"\r").decode("utf-8")  # no copy of the rest
    try:
        names = next(csv.reader([first]), [])
    except csv.Error as exc:
        raise FormatError(path, f"cannot parse the header: {exc}", line=1) from None
    seen = set()
    for name in names:
        if name.strip() and name in seen:
            raise FormatError(path, f"column {name!r} appears twice", line=1)
        seen.add(name)


def _first_bad_cell(path: Path, df: pd.DataFrame, col: str, offset: int = 0):
    series = df[col]
    num = pd.to_numeric(series, errors="coerce")
    bad = num.isna() & series.notna() & (series.astype(str).str.strip() != "")
    row = int(np.flatnonzero(bad.to_numpy())[0])
    return FormatError(path, f"non-numeric value {series.iloc[row]!r}", line=offset + row + 2, column=col)


#: rows pandas parses at a time: its tokenizer holds about three times a chunk's text, so a
#: whole 200 MB table at once would need 600 MB more than the values (peak memory; measured:
#: 1,024 rows of a 206 MB Keypoint3D table peak 40 MB below 4,096 and 340 MB below one chunk)
PARSE_ROWS = 1024


def _parse_chunks(path: Path, source, names=None):
    """DataFrames of :data:`PARSE_ROWS` rows (at least one, maybe empty: a header-only file).

    ``source``: the checked bytes, ``path`` itself (pandas then reads the file a buffer at
    a time, so its whole text is not held while it is parsed), or a stream of data lines
    with ``names`` their columns (no header line; :mod:`.csvsplit`'s parts).
    """
    def src():
        return io.BytesIO(source) if isinstance(source, bytes) else source

    head = {} if names is None else {"header": None, "names": names}
    try:
        with pd.read_csv(src(), low_memory=False, encoding="utf-8", chunksize=PARSE_ROWS,
                         compression=None, **head) as chunks:  # never by the file name: the bytes checked are parsed
            n = 0
            for chunk in chunks:
                n += 1
                yield chunk
        if n == 0:
            yield pd.read_csv(src(), nrows=0, encoding="utf-8", compression=None, **head)
    except (ValueError, OverflowError, UnicodeDecodeError) as exc:  # ParserError, EmptyDataError
        raise FormatError(path, f"cannot parse CSV: {_one_line(exc)}") from None


def _kept_columns(path: Path, columns, required_frame: bool, frame_column: str) -> list:
    """The columns a table keeps (index columns dropped: blank or ``Unnamed``); refuses a
    table without ``frame_column`` when ``required_frame``."""
    keep = [c for c in columns if str(c).strip() and not str(c).startswith("Unnamed")]
    if frame_column not in keep and required_frame:
        raise FormatError(path, f"no {frame_column!r} column (header must be "
                                f"',{frame_column},<columns>...')", line=1)
    return keep


def _fill_chunks(path: Path, chunks, keep: list, frame_column: str, frames, values, offset: int) -> int:
    """Write parsed chunks' frames and values into ``frames`` / ``values`` from row ``offset``
    (the first chunk's first row is on the file's line ``offset + 2``); returns the end row."""
    for df in chunks:
        end = offset + len(df)
        frames[offset:end], values[offset:end] = _chunk_values(path, df, keep, frame_column, offset)
        offset = end
    return offset


def _chunk_values(path: Path, df: pd.DataFrame, keep: list, frame_column: str, offset: int):
    """(frames (N,) int64, values (N, K) float64) of one parsed chunk; errors name the file's line."""
    if frame_column in keep:
        fr = pd.to_numeric(df[frame_column], errors="coerce")
        if fr.isna().any():
            row = int(np.flatnonzero(fr.isna().to_numpy())[0])
            raise FormatError(path, f"frame must be an integer, got {df[frame_column].iloc[row]!r}",
                              line=offset + row + 2, column=frame_column)
        if not np.all(fr == np.round(fr)):
            row = int(np.flatnonzero((fr != np.round(fr)).to_numpy())[0])
            raise FormatError(path, "frame values must be integers", line=offset + row + 2,
                              column=frame_column)
        out_of_range = ((fr < 0) | (fr > MAX_FRAME)).to_numpy()
        if out_of_range.any():
            row = int(np.flatnonzero(out_of_range)[0])
            raise FormatError(path, f"frame {fr.iloc[row]:g} is outside 0..{MAX_FRAME}",
                              line=offset + row + 2, column=frame_column)
        frames = fr.to_numpy().astype(np.int64)
    else:
        frames = np.arange(offset, offset + len(df), dtype=np.int64)
    cols = [c for c in keep if c != frame_column]
    kinds = dict(zip(df.columns, (d.kind for d in df.dtypes)))
    if all(kinds[c] in "fiub" for c in cols):  # the common case: every column numeric, one copy
        values = df[cols].to_numpy(dtype=np.float64)
    else:
        values = np.empty((len(df), len(cols)), dtype=np.float64)
        for j, col in enumerate(cols):
            s = df[col]
            if s.dtype.kind not in "fiub":
                num = pd.to_numeric(s, errors="coerce")
                if (num.isna() & s.notna() & (s.astype(str).str.strip() != "")).any():
                    raise _first_bad_cell(path, df, col, offset)
                s = num
            values[:, j] = s.to_numpy(dtype=np.float64)
    if np.isinf(values).any():
        row, j = (int(v[0]) for v in np.nonzero(np.isinf(values)))
        raise FormatError(path, "infinite value", line=offset + row + 2, column=str(cols[j]))
    return frames, values


def read_table(path, required_frame: bool = True, frame_column: str = "frame",
               max_rows: int | None = None, rows=None) -> Table:
    """Read a published-layout CSV.

    Parameters
    ----------
    path : str or Path
    required_frame : bool
        Raise if there is no ``frame`` column (else rows are numbered 0..N-1).
    frame_column : str
        Name of the frame column (``Frame`` in Raw3DTrackingData).
    max_rows : int, optional
        Read only the header and the first ``max_rows`` lines after it (with every check
        on those), for a first look at a large table (the app's first frame).
    rows : (R,) int, optional
        Only these data rows (0-based, increasing; rows past the end are left out). The
        whole text is checked, only these rows are parsed (:func:`.csvrows.pick_lines`);
        an error in them is reported as the whole file's read reports it.

    Raises
    ------
    FormatError
        Naming the file, line and column of the first problem.
    """
    path = Path(path)
    try:
        before = path.stat()
        raw = path.read_bytes() if max_rows is None else _read_head(path, max_rows)
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except IsADirectoryError:
        raise FormatError(path, "is a folder, not a CSV file") from None
    bom = raw.startswith(b"\xef\xbb\xbf")
    if bom:
        raw = raw[3:]
    if not raw or raw.isspace():
        raise FormatError(path, "file is empty")
    _check_text(path, raw)
    _check_field_counts(path, raw)
    _check_header(path, raw)
    if rows is not None:
        from .csvrows import read_rows  # the rows' lines only

        return read_rows(path, raw, rows, required_frame, frame_column)
    parsed = None
    if max_rows is None:  # a large plain table: in parts, on threads
        from .csvsplit import parse_in_parts

        parsed = parse_in_parts(path, raw, required_frame, frame_column)
    if parsed is None:
        most = raw.count(b"\n") + 1  # data rows at most (blank lines are skipped)
        whole = max_rows is None and not bom and len(raw) == before.st_size
        source = path if whole else raw  # the whole checked file: pandas re-reads it, its text is freed
        del raw
        parsed = _parse_table(path, source, most, required_frame, frame_column)
        if whole and _changed(path, before):
            raise FormatError(path, "the file changed while it was being read; read it again")
    frames, keep, values = parsed
    warnings = []
    if len(frames) and np.any(np.diff(frames) != 1):
        warnings.append(f"{path}: frame column is not consecutive "
                        f"({frames[0]}..{frames[-1]}, {len(frames)} rows)")
    return Table(path, frames, keep, values, warnings)


def _parse_table(path: Path, source, most: int, required_frame: bool, frame_column: str):
    """(frames (N,), column names, values (N, K)) parsed from ``source`` (checked bytes or the path)."""
    chunks = _parse_chunks(path, source)
    first = next(chunks)  # always one, maybe empty
    keep = _kept_columns(path, first.columns, required_frame, frame_column)
    frames = np.empty(most, np.int64)  # filled chunk by chunk: no second copy of the values
    values = np.empty((most, len([c for c in keep if c != frame_column])), np.float64)
    end = _fill_chunks(path, itertools.chain([first], chunks), keep, frame_column, frames, values, 0)
    return frames[:end], [str(c) for c in keep if c != frame_column], values[:end]


def _changed(path: Path, before: os.stat_result) -> bool:
    """True when the file's size, modification time or inode differ from ``before``."""
    now = path.stat()
    return (now.st_size, now.st_mtime_ns, now.st_ino) != (before.st_size, before.st_mtime_ns, before.st_ino)


def _read_head(path: Path, max_rows: int, chunk: int = 1 << 16) -> bytes:
    """The first ``max_rows + 1`` lines of a file (the header and ``max_rows`` rows)."""
    want = max(0, int(max_rows)) + 1
    parts, lines = [], 0
    with open(path, "rb") as fh:
        while lines < want:
            part = fh.read(chunk)
            if not part:
                break
            parts.append(part)
            lines += part.count(b"\n")
            chunk = min(chunk * 2, 1 << 24)
    raw = b"".join(parts)
    end = -1
    for _ in range(want):
        end = raw.find(b"\n", end + 1)
        if end < 0:
            return raw
    return raw[:end + 1]


def encode_table(frames, values, decimals: int = 6, index: bool = True,
                 block: int = 512, workers: int | None = None) -> bytes:
    """The body (no header) of a published-layout table as bytes.

    Rows are ``[index,]frame,values...`` with ``%.{decimals}f`` numbers and NaN as
    empty fields, encoded by the vectorised fixed-point encoder (:mod:`._fastcsv`,
    about 5 M values/s, text identical to printf); see :func:`encode_blocks`.

    Parameters
    ----------
    frames : (N,) int
    values : (N, K) float
    """
    return b"".join(encode_blocks(frames, values, decimals, index, block, workers))


def encode_blocks(frames, values, decimals: int = 6, index: bool = True, block: int = 512,
                  workers: int | None = None, blank=None):
    """:func:`encode_table` as an iterator of byte chunks (``block`` rows each, in order).

    The blocks are encoded by ``workers`` threads (default: up to 4, one per core;
    numpy releases the GIL in the encoder's passes) a few blocks ahead of the
    consumer, so a writer overlaps encoding with disk writes and never holds more
    than a few blocks of text.

    ``values`` may have more than two dimensions (N, ...): each row is its values in C
    order. ``blank``: bool, broadcastable to ``values``, fields written empty (as NaN),
    applied a block at a time (no blanked copy of the whole table).
    """
    frames = np.asarray(frames, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)

    def one(s):
        e = min(frames.size, s + block)
        ints = np.column_stack(([np.arange(s, e)] if index else []) + [frames[s:e]])
        v = values[s:e] if blank is None else np.where(blank[s:e], np.nan, values[s:e])
        return encode_rows(v.reshape(e - s, -1), decimals, ints)

    starts = list(range(0, frames.size, block))
    workers = min(4, os.cpu_count() or 1) if workers is None else int(workers)
    if workers <= 1 or len(starts) < 4:
        yield from (one(s) for s in starts)
        return
    from concurrent.futures import ThreadPoolExecutor

    ahead = 2 * workers
    with ThreadPoolExecutor(workers) as ex:
        pending = [ex.submit(one, s) for s in starts[:ahead]]
        for i in range(len(starts)):
            chunk = pending[i].result()
            pending[i] = None
            if i + ahead < len(starts):
                pending.append(ex.submit(one, starts[i + ahead]))
            yield chunk


def write_table(path, frames, columns, values, float_format: str = "%.6f",
                index: bool = True, frame_column: str = "frame", encoded: bytes | list | None = None,
                files=None) -> Path:
    """Write a table in the published layout, atomically.

    Header ``,frame,<columns>`` (blank-named pandas index column first, unless
    ``index=False``), one row per frame, NaN written as an empty field.

    Parameters
    ----------
    frames : (N,) int
    columns : sequence of str
    values : (N, len(columns)) float (ignored when ``encoded`` is given)
    float_format : str
        ``"%.Nf"`` (fast vectorised encoder) or any printf format such as ``"%r"``
        (exact round trips, slower).
    encoded : bytes or list of bytes, optional
        A body to reuse (identical tables in several files): :func:`encode_table`'s bytes, or
        :func:`encode_blocks`'s chunks as a list (no joined copy of the whole text).
    files : pop3d.atomic.FileSet, optional
        Stage the file in this set (committed with the others) instead of writing it now.
    """
    frames = np.asarray(frames, dtype=np.int64)
    head = ([""] if index else []) + [frame_column] + list(columns)
    if encoded is None:
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (frames.size, len(columns)):
            raise ValueError(f"values {values.shape} do not match {frames.size} frames x "
                             f"{len(columns)} columns")
        fixed = re.fullmatch(r"%\.(\d+)f", float_format)
        chunks = (encode_blocks(frames, values, int(fixed.group(1)), index) if fixed
                  else [_printf_body(frames, values, float_format, index)])
    else:
        chunks = [encoded] if isinstance(encoded, bytes) else encoded
    with (files.open(path, "wb") if files is not None else atomic_write(path, "wb")) as fh:
        fh.write((",".join(head) + "\n").encode())
        for chunk in chunks:  # streamed: the whole text is never held at once
            fh.write(chunk)
    return Path(path)


def _printf_body(frames, values, float_format: str, index: bool) -> bytes:
    row_fmt = ",".join((["%d"] if index else []) + ["%d"] + [float_format] * values.shape[1])
    out = []
    for s in range(0, frames.size, 2000):
        fv = frames[s:s + 2000].tolist()
        rows = values[s:s + 2000].tolist()
        if index:
            lines = [row_fmt % (s + i, f, *r) for i, (f, r) in enumerate(zip(fv, rows))]
        else:
            lines = [row_fmt % (f, *r) for f, r in zip(fv, rows)]
        out.append(_blank_nan("\n".join(lines) + "\n").encode())
    return b"".join(out)


def _blank_nan(text: str) -> str:
    # printf gives 'nan' (or '-nan'); the published files have empty fields.
    return text.replace("-nan", "").replace("nan", "")
