"""The Tools menu's *Batch...* on the shipped window: a real ``pop3d batch`` (LocalCluster of 2
worker processes) over a synthetic root of 2 sequences, progress per task, Cancel, and a GUI
that keeps running while the batch works."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from PySide6 import QtCore, QtWidgets

pytestmark = [pytest.mark.gui, pytest.mark.slow]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """2 sequences (2 birds, 1 s, 320x180 video), no clicks."""
    from pop3d.synth import run_synthesis

    r = tmp_path_factory.mktemp("appbatch") / "root"
    for k in (1, 2):
        run_synthesis(r, birds=2, seconds=1.0, seed=20 + k, resolution=(320, 180), video=True,
                      progress=False, sequence=k)
    return r


@pytest.fixture
def window(root, qtbot, tmp_path, monkeypatch):
    from app.__main__ import build_window
    from pop3d.batch.plan import sequence_folders
    from pop3d.state.session import Session

    folder = tmp_path / "settings"                      # never the user's QSettings
    folder.mkdir()
    for fmt in (QtCore.QSettings.Format.NativeFormat, QtCore.QSettings.Format.IniFormat):
        QtCore.QSettings.setPath(fmt, QtCore.QSettings.Scope.UserScope, str(folder))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(folder))
    win = build_window(Session.open(sequence_folders(root)[0], predictions=False), (1200, 800), 0, False,
                       "not needed")
    yield win
    dlg = getattr(win, "batch_dialog", None)
    if dlg is not None and dlg.running():
        dlg.process.kill()
        dlg.process.waitForFinished(10000)
    win.close()


def _open_batch(win):
    from app.batch_dialog import install_batch_action

    tools = next(a.menu() for a in win.menuBar().actions() if a.text().replace("&", "") == "Tools")
    action = install_batch_action(tools, win)
    assert action in tools.actions() and action.text() == "Batch..."
    action.trigger()
    return win.batch_dialog


def test_batch_from_the_tools_menu_runs_every_task_without_blocking_the_gui(window, root, qtbot, tmp_path):
    dlg = _open_batch(window)
    assert dlg.isVisible() and dlg.root == root.resolve()
    for s, box in dlg.step_boxes.items():
        box.setChecked(s in ("run", "export"))
    dlg.format_box.setCurrentText("coco")
    dlg.out_edit.setText(str(tmp_path / "export"))
    dlg.export_options.setText("--no-images --every 10")
    ticks = []
    timer = QtCore.QTimer()
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    timer.start(50)
    dlg.start_button.click()
    assert dlg.running() and not dlg.start_button.isEnabled() and dlg.cancel_button.isEnabled()
    qtbot.waitUntil(lambda: dlg.exit_code is not None, timeout=300000)
    timer.stop()
    assert dlg.exit_code == 0, dlg.status.text()
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert len(ticks) > 20 and max(gaps) < 2.5            # the event loop kept running
    status = {k: r["status"] for k, r in dlg.results.items()}
    seqs = sorted(r["sequence"] for r in dlg.results.values() if r["step"] == "run")
    assert status == {**{f"run:{s}": "skipped" for s in seqs}, **{f"export:{s}": "done" for s in seqs},
                      "export-merge": "done"}
    assert all("no manual clicks" in dlg.results[f"run:{s}"]["reason"] for s in seqs)
    assert dlg.table.rowCount() == 5 and dlg.bar.value() == dlg.bar.maximum() == 5
    shown = {dlg.table.item(r, 0).text(): dlg.table.item(r, 1).text() for r in range(5)}
    assert shown == status
    assert dlg.status.text().startswith("finished: 3 done, 2 skipped, 0 failed")
    coco = json.loads((tmp_path / "export" / "annotations.json").read_text())
    assert {im["file_name"].split("/")[2] for im in coco["images"]} == set(seqs)
    assert dlg.start_button.isEnabled() and not dlg.cancel_button.isEnabled()


def test_cancel_stops_the_batch_and_says_so(window, qtbot, tmp_path):
    dlg = _open_batch(window)
    for s, box in dlg.step_boxes.items():
        box.setChecked(s == "gapfill")
    assert dlg.arguments()[4:6] == ["--steps", "gapfill"] and "--events" in dlg.arguments()
    dlg.start_button.click()
    qtbot.waitUntil(lambda: dlg.table.rowCount() == 2, timeout=120000)   # planned, cluster starting
    dlg.cancel_button.click()
    qtbot.waitUntil(lambda: dlg.exit_code is not None, timeout=60000)
    assert dlg.cancelled and not dlg.running()
    if dlg.exit_code == 0:  # the small batch ended before the interrupt reached it (a busy machine): said so
        c = dlg.counts()  # the module's root: an earlier test may have left the gap fills up to date (skipped)
        assert dlg.status.text().startswith("finished before Cancel took effect") and c["done"] + c["skipped"] == 2
        assert c["failed"] == 0 and f"{c['done']} done, {c['skipped']} skipped" in dlg.status.text()
    else:
        assert dlg.exit_code == 130 and dlg.status.text().startswith("cancelled")
    assert dlg.start_button.isEnabled()


def test_no_step_is_refused(window, qtbot):
    dlg = _open_batch(window)
    for box in dlg.step_boxes.values():
        box.setChecked(False)
    assert dlg.start() is False and not dlg.running()
    assert "at least one step" in dlg.status.text()


def test_dataset_root_of_a_sequence(root):
    from app.batch_dialog import dataset_root_of
    from pop3d.batch.plan import sequence_folders

    seq = sequence_folders(root)[0]
    assert dataset_root_of(seq) == root.resolve()
    assert dataset_root_of(Path(seq) / "nowhere") == (Path(seq) / "nowhere").resolve()
    assert isinstance(QtWidgets.QApplication.instance(), QtWidgets.QApplication)
