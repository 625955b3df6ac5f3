"""A sequence's Annotation tables, read concurrently and laid onto (frame, bird, point) rows.

:func:`read_sequence <pop3d.io.dataset.read_sequence>` and the app's background loader
(:mod:`pop3d.state.table_loader`) both read the tables through :func:`read_jobs`: one
:class:`TableJob` per file (Keypoint2D, Keypoint3D, BBox, Keypoint2DFiltered), parsed by a
few threads (pandas' C parser releases the GIL for most of its work), each checked as
:func:`pop3d.io.csvtable.read_table` checks it (errors name file, line and column).

A Keypoint2DFiltered file whose bytes equal its camera's Keypoint2D file (the synthetic
sessions write them so) is not parsed a second time: the Keypoint2D rows are handed out
for both, with the problems named after each file.
"""

from __future__ import annotations

import os
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from ..errors import FormatError
from .csvtable import read_table
from .layout import parse_bbox_columns, parse_point_columns

__all__ = ["TableJob", "Landed", "table_jobs", "read_job", "read_jobs", "frame_count",
           "same_bytes", "twin_of", "lay_table", "row_positions"]

#: columns of each kind's values: x/y (2D px), x/y/z (3D world mm), the box fields
_COORDS = {"keypoint2d": "xy", "keypoint2d_filtered": "xy", "keypoint3d": "xyz", "bbox": None}
_READ_ORDER = ("keypoint3d", "keypoint2d", "bbox", "keypoint2d_filtered")  # 3D first: timeline gaps, 3D panel


@dataclass(frozen=True)
class TableJob:
    """One table to read.

    Attributes
    ----------
    kind : str
        ``"keypoint2d"``, ``"keypoint3d"``, ``"bbox"`` or ``"keypoint2d_filtered"``.
    camera : int
        Camera index (for the 3D table: the camera whose file is read).
    path : Path
    also : Path or None
        A Keypoint2DFiltered file to hand the same rows out for when its bytes equal ``path``'s.
    """

    kind: str
    camera: int
    path: Path
    also: Path | None = None


@dataclass
class Landed:
    """One table's rows, laid out by bird and point.

    Attributes
    ----------
    job : TableJob
    rows : (R,) int64
        Video frame of each row (0..F-1, unique).
    values : (R, B, P, 2 or 3) float64 px or world mm, or (R, B, 4) px (x, y, w, h) for boxes;
        NaN = missing.
    problems : list of str
        What was odd but usable.
    """

    job: TableJob
    rows: np.ndarray
    values: np.ndarray
    problems: list[str]


def table_jobs(files: dict, cams: list[str], kinds=_READ_ORDER) -> list[TableJob]:
    """The jobs for the existing files of ``kinds``, in :data:`_READ_ORDER` (what the views draw first).

    ``files`` maps camera name to :func:`pop3d.io.layout.sequence_files`. The 3D table
    is read from the first camera that has one (every camera carries the same file).
    """
    jobs: list[TableJob] = []
    for kind in (k for k in _READ_ORDER if k in kinds):
        for ci, c in enumerate(cams):
            path = files[c][kind]
            if not path.exists():
                continue
            if kind == "keypoint2d_filtered" and any(j.also == path for j in jobs):
                continue
            also = None
            if kind == "keypoint2d" and "keypoint2d_filtered" in kinds:
                filt = files[c]["keypoint2d_filtered"]
                also = filt if filt.exists() and same_bytes(path, filt) else None
            jobs.append(TableJob(kind, ci, path, also))
            if kind == "keypoint3d":
                break
    return jobs


def same_bytes(a: Path, b: Path, chunk: int = 1 << 22) -> bool:
    """True when two files hold the same bytes (sizes first, then 4 MiB at a time)."""
    if a.stat().st_size != b.stat().st_size:
        return False
    with open(a, "rb") as fa, open(b, "rb") as fb:
        while True:
            x = fa.read(chunk)
            if x != fb.read(chunk):
                return False
            if not x:
                return True


def frame_count(tables) -> int:
    """F, the video frames tables span (largest frame number + 1).

    Raises
    ------
    FormatError
        When a table's frame numbers reach far beyond its rows (naming file and line):
        an absurd ``frame 99999999`` must not make the reader allocate hundreds of GiB.
    """
    n = 0
    for t in tables:
        if not len(t.frames):
            continue
        top = int(t.frames.max())
        limit = _FRAME_SPREAD * len(t.frames) + _FRAME_SLACK
        if top >= limit:
            row = int(np.argmax(t.frames))
            raise FormatError(t.path, f"frame {top} is far beyond the {len(t.frames)} rows of the "
                                      f"table (at most {limit - 1} accepted)", line=row + 2,
                              column="frame")
        n = max(n, top + 1)
    return n


#: A table may skip frames, but its largest frame number must stay within this many times
#: its row count (plus :data:`_FRAME_SLACK`).
_FRAME_SPREAD = 2
_FRAME_SLACK = 1000


def row_positions(table, n_frames: int, problems: list, prefix: bool = False) -> np.ndarray:
    """(R,) the table's frames, checked to lie in 0..F-1 and be unique (FormatError otherwise)."""
    rows = table.frames
    bad = (rows < 0) | (rows >= n_frames)
    if bad.any():
        raise FormatError(table.path, f"frame {int(rows[bad][0])} is outside 0..{n_frames - 1}",
                          column="frame")
    if np.unique(rows).size != rows.size:
        raise FormatError(table.path, "duplicate frame numbers", column="frame")
    if prefix:  # the first rows only: the full read reports the rest
        return rows
    problems.extend(table.warnings)
    if rows.size < n_frames:
        what = "header only, no rows" if rows.size == 0 else f"{rows.size} rows"
        problems.append(f"{table.path.name}: {what} for {n_frames} video frames "
                        "(the missing frames are left NaN)")
    return rows


def lay_table(table, kind: str, birds, points, n_frames: int, problems: list,
              prefix: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(rows (R,), values (R, B, P, coords) or (R, B, 4)) of a read table; see :class:`Landed`."""
    coords = _COORDS[kind]
    if coords is None:
        index, unknown = parse_bbox_columns(table.columns, birds)
        shape: tuple[int, ...] = (len(birds), 4)
    else:
        index, unknown = parse_point_columns(table.columns, birds, points, coords)
        shape = (len(birds), len(points), len(coords))
        expected = int(np.prod(shape))
        found = int((index[:, 0] >= 0).sum())
        if found < expected and not prefix:
            problems.append(f"{table.path.name}: {expected - found} expected column(s) missing "
                            "(left NaN)")
    if unknown and not prefix:
        problems.append(f"{table.path.name}: {len(unknown)} unknown column(s), e.g. {unknown[0]!r}")
    rows = row_positions(table, n_frames, problems, prefix)
    ok = index[:, 0] >= 0
    if ok.all() and len(ok) == int(np.prod(shape)) and \
            np.array_equal(np.ravel_multi_index(tuple(index.T), shape), np.arange(len(ok))):
        return rows, table.values.reshape((rows.size,) + shape)  # published column order: a view, no copy
    out = np.full((rows.size,) + shape, np.nan)
    at = (np.arange(rows.size)[:, None],) + tuple(i[None] for i in index[ok].T)
    out[at] = table.values[:, ok]
    return rows, out


def read_job(job: TableJob, birds, points, n_frames: int, reader: Callable = read_table,
             max_rows: int | None = None) -> Landed:
    """Read and lay out one table (``max_rows``: only its first rows, all checks on those)."""
    problems: list[str] = []
    table = reader(job.path) if max_rows is None else reader(job.path, max_rows=max_rows)
    rows, values = lay_table(table, job.kind, birds, points, n_frames, problems, max_rows is not None)
    return Landed(job, rows, values, problems)


def twin_of(landed: Landed, path: Path) -> Landed:
    """The Keypoint2DFiltered table ``path`` whose bytes equal the Keypoint2D table ``landed``:
    the same rows, the problems named after ``path``."""
    old, new = landed.job.path.name, Path(path).name
    problems = [p.replace(old, new) for p in landed.problems]
    return Landed(TableJob("keypoint2d_filtered", landed.job.camera, Path(path)), landed.rows,
                  landed.values, problems)


def read_jobs(jobs, birds, points, n_frames: int, reader: Callable = read_table,
              workers: int | None = None, cancelled: Callable[[], bool] = lambda: False,
              max_rows: int | None = None) -> Iterator[Landed]:
    """Read the jobs on ``workers`` threads (default: one per core, at most 4), yielding each as it lands.

    A job's :attr:`TableJob.also` twin is yielded right after it. ``cancelled()`` is
    asked before each job starts; once it says True no new job starts (those reading
    finish) and the iterator ends. A job's error (FormatError naming file, line and
    column) is raised from the iterator when that job lands; jobs not yet started are
    dropped.
    """
    jobs = list(jobs)
    workers = min(4, os.cpu_count() or 1) if workers is None else max(1, int(workers))

    def one(job):
        return None if cancelled() else read_job(job, birds, points, n_frames, reader, max_rows)

    with ThreadPoolExecutor(workers, thread_name_prefix="read-table") as ex:
        try:
            order = {ex.submit(one, j): i for i, j in enumerate(jobs)}
            pending = set(order)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=order.__getitem__):
                    del order[fut]  # no reference to a landed table is kept here (memory)
                    landed = fut.result()
                    del fut
                    if landed is None:
                        continue
                    yield landed
                    if landed.job.also is not None:
                        yield twin_of(landed, landed.job.also)
                    del landed
                del done
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
