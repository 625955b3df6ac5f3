"""JobRunner: results on the GUI thread, progress, Cancel, newest request wins, errors reported."""

import threading

import pytest
from PySide6 import QtCore

from app.job_runner import JobBar, JobRunner

pytestmark = pytest.mark.gui


def _slow(release: threading.Event, value):
    n = 0
    while not release.wait(0.005):
        n += 1
        yield min(n / 1000, 0.99), f"step {n}"
    return value


def _quick(value):
    yield 0.5, "half"
    return value


def _broken():
    yield 0.1
    raise ValueError("bad input in frame 7")


def test_newest_request_wins_and_results_arrive_on_the_gui_thread(qtbot):
    runner = JobRunner()
    got, threads = [], []
    runner.finished.connect(lambda name, r: (got.append((name, r)), threads.append(QtCore.QThread.currentThread())))
    release = threading.Event()
    with qtbot.waitSignal(runner.progress, timeout=10000):
        runner.start("propagate", _slow, release, "old")
    with qtbot.waitSignals([runner.cancelled, runner.finished], timeout=10000):
        runner.start("propagate", _quick, "new")  # cancels the first one
    release.set()
    qtbot.waitUntil(lambda: not runner.is_running(), timeout=10000)
    assert got == [("propagate", "new")]
    assert threads == [QtCore.QCoreApplication.instance().thread()]


def test_cancel_and_failure_are_reported(qtbot):
    runner = JobRunner()
    bar = JobBar(runner)
    qtbot.addWidget(bar)
    release = threading.Event()
    with qtbot.waitSignal(runner.progress, timeout=10000):
        runner.start("qa", _slow, release, 1)
    assert bar.cancel_button.isVisibleTo(bar)
    with qtbot.waitSignal(runner.cancelled, timeout=10000) as sig:
        qtbot.mouseClick(bar.cancel_button, QtCore.Qt.MouseButton.LeftButton)
    assert sig.args == ["qa"] and "cancelled" in bar.label.text()
    with qtbot.waitSignal(runner.failed, timeout=10000) as sig:
        runner.start("gap filling", _broken)
    assert sig.args[0] == "gap filling" and "bad input in frame 7" in sig.args[1]
    qtbot.waitUntil(lambda: not runner.is_running(), timeout=10000)
    assert not bar.cancel_button.isVisibleTo(bar)


def test_plain_functions_and_callbacks(qtbot):
    runner = JobRunner()
    seen = []
    with qtbot.waitSignal(runner.finished, timeout=10000):
        runner.start("sum", sum, [1, 2, 3], on_done=seen.append)
    assert seen == [6]
