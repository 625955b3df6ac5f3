"""A sequence's tables read on a worker thread while the app already shows the first frame.

:meth:`Session.open(..., background=True) <pop3d.state.session.Session.open>` reads what
the first frame needs (calibration, sync, frame count, birds: ``read_sequence(tables="none")``,
sub-second) and the first :data:`HEAD_ROWS` rows of every table (so the first frames
already show their points), then starts a :class:`TableLoader`. The loader's thread
parses the tables (:func:`pop3d.io.seqtables.read_jobs`, all checks kept) and queues each
one as it lands; the session's owner takes them on its own thread
(:meth:`Session.land_tables <pop3d.state.session.Session.land_tables>`, the app calls it
from a timer), so the arrays the views draw are only ever written on the GUI thread.

GUI-free: threads, numpy and psygnal only.
"""

from __future__ import annotations

import os
import queue
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import Pop3dError
from ..io.csvtable import read_table
from ..io.dataset import lay_landed
from ..io.layout import sequence_files
from ..io.seqtables import Landed, read_jobs, table_jobs

__all__ = ["LoadState", "TableLoader", "HEAD_ROWS", "SHOWN_KINDS", "sequence_jobs", "prepare_loader"]

#: Rows of every table read before the window opens (frames 0..HEAD_ROWS-1 show at once).
HEAD_ROWS = 64


@dataclass(frozen=True)
class LoadState:
    """Where a background load stands.

    Attributes
    ----------
    done, total : int
        Tables landed (taken by the owner) and tables in all.
    finished : bool
        The loader's thread has stopped (done, cancelled or failed) and nothing is left to take.
    cancelled : bool
    error : str or None
        One line naming the file, line and column of the table that could not be read.
    checking : bool
        The loader's thread is still checking the files already shown (the propagated
        results' CRC-32) before it reads the tables.
    damaged : str or None
        One line naming a shown file that failed its check (its points may be wrong).
    """

    done: int
    total: int
    finished: bool = False
    cancelled: bool = False
    error: str | None = None
    checking: bool = False
    damaged: str | None = None

    @property
    def fraction(self) -> float:
        """done / total (1 when there is nothing to load)."""
        return self.done / self.total if self.total else 1.0


#: the tables a session shows (the filtered 2D are not drawn: 390 MB at 36k frames x 10 birds saved)
SHOWN_KINDS = ("keypoint2d", "keypoint3d", "bbox")


def sequence_jobs(seq, kinds=SHOWN_KINDS) -> list:
    """:class:`~pop3d.io.seqtables.TableJob` list of a sequence's existing tables of ``kinds``."""
    cams = [c.name for c in seq.cameras]
    files = {c: sequence_files(seq.path, seq.name, c) for c in cams}
    return table_jobs(files, cams, kinds)


class TableLoader:
    """Reads tables on one worker thread (which parses on ``workers`` threads); the owner takes them.

    Parameters
    ----------
    jobs : list of TableJob
    birds, points : sequences of str
        The sequence's birds (B) and points (P), in its order.
    n_frames : int
        F; a table with a frame outside 0..F-1 fails the load (naming the file).
    reader : callable, optional
        ``reader(path) -> Table``, default :func:`pop3d.io.csvtable.read_table`. A caller
        may wrap it (a test slows it down to see the window before the tables).
    workers : int, optional
        Parsing threads (default: one per core but one, at most 4: a core stays free for the
        GUI thread, and each parse holds about 2.5 times its table in memory).
    species : pop3d.species.Species, optional
        When given, the gaps and body-axis references of a landed 3D table covering every
        frame are computed on the worker thread (:attr:`derived`).
    checks : list of callables, optional
        ``check(cancelled) -> bool`` run on the worker thread before the tables, raising
        :class:`~pop3d.errors.Pop3dError` for a damaged file (False: cancelled), e.g.
        :meth:`pop3d.io.npz.MappedNpz.verify` of the memory-mapped propagated results.
    """

    def __init__(self, jobs, birds, points, n_frames: int, reader: Callable = read_table,
                 workers: int | None = None, species=None, checks=()) -> None:
        self.jobs = list(jobs)
        self.checks = list(checks)
        self._checking = threading.Event()
        self._damaged: str | None = None
        self.species = species
        #: 3D table path -> what the session derives from its points (see :func:`derive_3d`),
        #: computed on the worker thread so that the GUI thread need not
        self.derived: dict = {}
        if workers is None:
            workers = min(4, max(1, (os.cpu_count() or 1) - 1))
        self._args = (list(birds), list(points), int(n_frames), reader, workers)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._cancel = threading.Event()
        self._stopped = threading.Event()
        self._taken = 0
        self._landed: set = set()
        self._error: str | None = None
        self._thread = threading.Thread(target=self._run, name="load-tables", daemon=True)

    def start(self) -> TableLoader:
        """Start the worker thread (once); returns self."""
        if not self.started:
            self._thread.start()
        return self

    @property
    def started(self) -> bool:
        """The worker thread has been started."""
        return self._thread.ident is not None

    def _run(self) -> None:
        birds, points, n_frames, reader, workers = self._args
        try:
            self._run_checks()
            for landed in read_jobs(self.jobs, birds, points, n_frames, reader, workers,
                                    cancelled=self._cancel.is_set):
                if landed.job.kind == "keypoint3d" and self.species is not None:
                    self.derived[landed.job.path] = derive_3d(landed, n_frames, self.species)
                self._queue.put(landed)
        except Pop3dError as exc:
            self._error = str(exc)
        except (OSError, MemoryError) as exc:
            self._error = f"tables not loaded: {type(exc).__name__}: {exc}"
        except Exception as exc:  # a bug: say so in the window instead of dying silently in a thread
            self._error = f"tables not loaded (internal error, please report): {type(exc).__name__}: {exc}"
            raise
        finally:
            self._stopped.set()

    def _run_checks(self) -> None:
        """The checks, first (a damaged file is reported; the tables are read all the same)."""
        self._checking.set()
        try:
            for check in self.checks:
                try:
                    if not check(self._cancel.is_set):
                        return
                except Pop3dError as exc:
                    self._damaged = f"{exc}: the points shown from it may be wrong (run the step again)"
        finally:
            self._checking.clear()

    def take(self) -> list[Landed]:
        """The tables landed since the last call (any thread; the owner lays them out)."""
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                break
        self._taken += len(out)
        self._landed.update(la.job.path for la in out)
        return out

    def missing(self) -> list[str]:
        """Problems for a load that stopped short: the error, and the tables never laid in."""
        out = [m for m in (self._damaged, self._error) if m]
        done = {la for la in self._landed}
        lost = [j.path.name for j in self.jobs if j.path not in done]
        lost += [j.also.name for j in self.jobs if j.also is not None and j.also not in done]
        if lost and (self._cancel.is_set() or self._error):
            why = "cancelled" if self._cancel.is_set() and not self._error else "the load failed"
            out.append(f"tables not loaded ({why}; shown empty): {', '.join(lost)}")
        return out

    def cancel(self) -> None:
        """Start no further table; the ones being parsed finish (a few seconds at most) and are dropped."""
        self._cancel.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the worker thread stopped (True if it did within ``timeout`` s; at once without jobs)."""
        return not (self.jobs or self.checks) or self._stopped.wait(timeout)

    @property
    def state(self) -> LoadState:
        """:class:`LoadState` as of the last :meth:`take`."""
        total = len(self.jobs) + sum(j.also is not None for j in self.jobs)
        finished = (self._stopped.is_set() or not (self.jobs or self.checks)) and self._queue.empty()
        checking = bool(self.checks) and not self._stopped.is_set() and (self._checking.is_set() or not self.started)
        return LoadState(self._taken, total, finished, self._cancel.is_set(), self._error, checking, self._damaged)


def prepare_loader(seq, kinds=SHOWN_KINDS, reader: Callable | None = None, workers: int | None = None,
                   head_rows: int = HEAD_ROWS, checks=()) -> TableLoader:
    """Give a ``read_sequence(tables="none")`` sequence writable arrays for ``kinds``, their first
    rows, and a loader (not started) for the rest.

    ``kinds``: of ``"keypoint3d"``, ``"keypoint2d"``, ``"bbox"``. Their arrays become NaN
    (F, B, P, 3), (C, F, B, P, 2), (C, F, B, 4) and the first ``head_rows`` rows of each
    table are laid in now (checked as always; a first look that fails is left to the full
    read, which reports it). The other arrays stay as they are (read-only NaN views).
    ``checks``: see :class:`TableLoader`.
    """
    reader = read_table if reader is None else reader
    attr = {"keypoint3d": "points3d", "keypoint2d": "points2d", "bbox": "bbox"}
    for k in kinds:
        setattr(seq, attr[k], np.full(getattr(seq, attr[k]).shape, np.nan))
    jobs = sequence_jobs(seq, tuple(kinds))
    birds, points, n_frames = list(seq.birds), list(seq.point_names), seq.n_frames
    try:
        head = list(read_jobs(jobs, birds, points, n_frames, reader, workers, max_rows=head_rows))
        lay_landed(seq, head, [])
    except Pop3dError:
        pass  # the full read raises it again, naming file, line and column
    return TableLoader(jobs, birds, points, n_frames, reader, workers, seq.species, checks)


def derive_3d(landed: Landed, n_frames: int, species) -> dict | None:
    """What a session derives from a 3D table covering frames 0..F-1 in order: ``gaps``
    (:func:`pop3d.state.lanes.body_gaps`) and ``axes`` (body index -> marker reference,
    :func:`pop3d.state.body_axes.marker_reference`); None for a table with other rows."""
    from .body_axes import marker_reference
    from .lanes import body_gaps

    if landed.rows.size != n_frames or not np.array_equal(landed.rows, np.arange(n_frames)):
        return None
    pts = landed.values
    axes = {bi: marker_reference(pts, species.body_marker_index(bi)) for bi in range(len(species.bodies))}
    return {"gaps": body_gaps(pts, species), "axes": axes}
