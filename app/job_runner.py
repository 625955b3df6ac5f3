"""JobRunner: background work (propagation, QA, gap filling) with progress and Cancel.

A job is a generator function. It runs in a QThread; each value it yields is
progress: a fraction in [0, 1], or ``(fraction, message)``. Its return value
(``StopIteration.value``) is the result. Results, progress and errors reach the
GUI thread through queued Qt signals, so slots may touch widgets.

Per job name, the newest request wins: starting a job while one of the same
name runs cancels the old one (it stops at its next ``yield``) and its result
is dropped. :meth:`JobRunner.cancel` does the same on request (the Cancel
button). Jobs must not touch widgets or the Session: they work on copies and
return their result.
"""

from __future__ import annotations

import threading
import traceback

from PySide6 import QtCore, QtWidgets

__all__ = ["JobRunner", "JobBar", "Cancelled"]


class Cancelled(Exception):
    """Raised inside a job's thread when it was cancelled (never reaches the GUI)."""


class _Worker(QtCore.QObject):
    progress = QtCore.Signal(int, float, str)  # job id, fraction, message
    done = QtCore.Signal(int, object)
    failed = QtCore.Signal(int, str)
    cancelled = QtCore.Signal(int)

    def __init__(self, job_id: int, fn, args, kwargs):
        super().__init__()
        self.job_id, self.fn, self.args, self.kwargs = job_id, fn, args, kwargs
        self.stop = threading.Event()

    def run(self) -> None:
        try:
            gen = self.fn(*self.args, **self.kwargs)
            result = None
            if hasattr(gen, "__next__"):
                while True:
                    if self.stop.is_set():
                        gen.close()
                        raise Cancelled
                    try:
                        value = next(gen)
                    except StopIteration as stop:
                        result = stop.value
                        break
                    frac, msg = value if isinstance(value, tuple) else (value, "")
                    self.progress.emit(self.job_id, float(frac), str(msg))
            else:
                result = gen
            if self.stop.is_set():
                raise Cancelled
            self.done.emit(self.job_id, result)
        except Cancelled:
            self.cancelled.emit(self.job_id)
        except Exception as exc:  # reported to the user, with the traceback in the log
            self.failed.emit(self.job_id, f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=6)}")


class JobRunner(QtCore.QObject):
    """Run generator jobs in worker threads; deliver results on the GUI thread.

    Signals
    -------
    progress(str, float, str)
        Job name, fraction done, message.
    finished(str, object)
        Job name, result (only for the newest request of that name).
    failed(str, str)
        Job name, error message.
    cancelled(str)
        Job name.
    busy_changed(bool)
        Whether any job runs.
    """

    progress = QtCore.Signal(str, float, str)
    finished = QtCore.Signal(str, object)
    failed = QtCore.Signal(str, str)
    cancelled = QtCore.Signal(str)
    busy_changed = QtCore.Signal(bool)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self._next = 0
        self._current: dict[str, int] = {}  # name -> newest job id
        self._jobs: dict[int, tuple[str, QtCore.QThread, _Worker]] = {}
        self._callbacks: dict[int, object] = {}

    def start(self, name: str, fn, *args, on_done=None, **kwargs) -> int:
        """Run ``fn(*args, **kwargs)`` (a generator function, or a plain one) in the background.

        A running job of the same ``name`` is cancelled. ``on_done(result)`` is
        called on the GUI thread after ``finished``. Returns the job id.
        """
        self.cancel(name)
        self._next += 1
        jid = self._next
        thread = QtCore.QThread()
        worker = _Worker(jid, fn, args, kwargs)
        worker.moveToThread(thread)
        thread.started.connect(worker.run)
        worker.progress.connect(self._on_progress, QtCore.Qt.ConnectionType.QueuedConnection)
        worker.done.connect(self._on_done, QtCore.Qt.ConnectionType.QueuedConnection)
        worker.failed.connect(self._on_failed, QtCore.Qt.ConnectionType.QueuedConnection)
        worker.cancelled.connect(self._on_cancelled, QtCore.Qt.ConnectionType.QueuedConnection)
        self._jobs[jid] = (name, thread, worker)
        self._current[name] = jid
        if on_done is not None:
            self._callbacks[jid] = on_done
        was_busy = len(self._jobs) > 1
        thread.start()
        if not was_busy:
            self.busy_changed.emit(True)
        return jid

    def cancel(self, name: str | None = None) -> None:
        """Cancel the job ``name`` (or every job); it stops at its next yield."""
        for n, _, worker in list(self._jobs.values()):
            if name is None or n == name:
                worker.stop.set()
        if name is None:
            self._current.clear()
        else:
            self._current.pop(name, None)

    def is_running(self, name: str | None = None) -> bool:
        """Whether a (named) job runs."""
        return any(name is None or n == name for n, _, _ in self._jobs.values())

    def shutdown(self, timeout_ms: int = 10000) -> None:
        """Cancel everything and wait for the threads (before the window closes)."""
        self.cancel()
        for _, thread, _ in list(self._jobs.values()):
            thread.quit()
            thread.wait(timeout_ms)

    # ----- delivery (GUI thread) --------------------------------------------------
    def _newest(self, jid: int) -> str | None:
        name = self._jobs[jid][0] if jid in self._jobs else None
        return name if name is not None and self._current.get(name) == jid else None

    def _retire(self, jid: int) -> None:
        _, thread, worker = self._jobs.pop(jid)
        self._callbacks.pop(jid, None)
        thread.quit()
        thread.wait(5000)
        worker.deleteLater()
        thread.deleteLater()
        if not self._jobs:
            self.busy_changed.emit(False)

    def _on_progress(self, jid: int, frac: float, msg: str) -> None:
        name = self._newest(jid)
        if name is not None:
            self.progress.emit(name, frac, msg)

    def _on_done(self, jid: int, result) -> None:
        name = self._newest(jid)
        cb = self._callbacks.get(jid)
        if name is not None:
            self._current.pop(name, None)
        self._retire(jid)
        if name is not None:
            self.finished.emit(name, result)
            if cb is not None:
                cb(result)

    def _on_failed(self, jid: int, msg: str) -> None:
        name = self._newest(jid)
        if name is not None:
            self._current.pop(name, None)
        self._retire(jid)
        if name is not None:
            self.failed.emit(name, msg)

    def _on_cancelled(self, jid: int) -> None:
        name = self._jobs[jid][0]
        self._retire(jid)
        self.cancelled.emit(name)


#: widest a JobBar's line is drawn, px (longer lines are clipped)
LINE_MAX_PX = 640


class JobBar(QtWidgets.QWidget):
    """A progress bar, a message and a Cancel button bound to a :class:`JobRunner`."""

    def __init__(self, runner: JobRunner, parent=None) -> None:
        super().__init__(parent)
        self.runner = runner
        lay = QtWidgets.QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.label = QtWidgets.QLabel("", self)
        self.label.setMaximumWidth(LINE_MAX_PX)  # a 10-bird headline clips here instead of widening the window
        self.bar = QtWidgets.QProgressBar(self)
        self.bar.setRange(0, 1000)
        self.bar.setMaximumWidth(220)
        self.cancel_button = QtWidgets.QPushButton("Cancel", self)
        self.cancel_button.clicked.connect(lambda: runner.cancel())
        for w in (self.label, self.bar, self.cancel_button):
            lay.addWidget(w)
        runner.progress.connect(self._on_progress)
        runner.finished.connect(lambda name, _r: self.label.setText(f"{name}: done"))
        runner.failed.connect(lambda name, msg: self.label.setText(f"{name} failed: {msg.splitlines()[0]}"))
        runner.cancelled.connect(lambda name: self.label.setText(f"{name}: cancelled"))
        runner.busy_changed.connect(self._on_busy)
        self._on_busy(False)

    def _on_progress(self, name: str, frac: float, msg: str) -> None:
        self.bar.setValue(int(round(1000 * min(max(frac, 0.0), 1.0))))
        self.label.setText(f"{name}: {msg}" if msg else name)

    def _on_busy(self, busy: bool) -> None:
        self.bar.setVisible(busy)
        self.cancel_button.setVisible(busy)
        if busy:
            self.bar.setValue(0)
