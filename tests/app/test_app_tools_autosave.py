"""Kill the app between edits (kill -9, even in the middle of a drag) and reopen it: the work is back."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.gui
REPO = Path(__file__).resolve().parents[2]

_APP = textwrap.dedent("""
    import json, os, signal, sys
    sys.path[:0] = [%(repo)r, %(tests)r]
    from pop3d.synth.builder import walking_sequence
    from PySide6 import QtCore, QtWidgets
    from PySide6.QtTest import QTest
    from app.main_window import MainWindow
    from pop3d.state.session import Flags, Session
    import numpy as np

    app = QtWidgets.QApplication([])
    flags = Flags(np.array([30]), np.array([1]), np.array([0]), np.array(["gesd"], object), np.ones(1))
    win = MainWindow(Session(walking_sequence(), flags=flags), vtk=False)
    win.resize(1400, 900)
    win.show()
    QTest.qWaitForWindowExposed(win)
    p2 = win.add_tools(workspace=%(root)r)
    ctrl = p2.controller
    Left, NoMod = QtCore.Qt.MouseButton.LeftButton, QtCore.Qt.KeyboardModifier.NoModifier

    def widget_point(cam, xy):
        w = ctrl.px_to_widget(cam, xy)
        return QtCore.QPoint(round(w.x()), round(w.y()))

    if sys.argv[1] == "edit":
        win.session.playhead.frame = 30
        app.processEvents()
        for k, (cam, xy) in enumerate([(0, (100.0, 50.0)), (1, (120.0, 60.0)), (2, (140.0, 70.0))]):
            ctrl.set_keypoint(k)
            QTest.mouseClick(win.grid.views[cam].viewport(), Left, NoMod, widget_point(cam, xy))
            app.processEvents()
        p2.review_panel.select_row(0)
        p2.review_panel.give_verdict("reject")
        done = p2.doc.snapshot()
        # a drag in progress when the process dies: press and move, no release
        ctrl.set_keypoint(0)
        a = widget_point(0, done["annotations"][0][4])
        view = win.grid.views[0].viewport()
        QTest.mousePress(view, Left, NoMod, a)
        QTest.mouseMove(view, a + QtCore.QPoint(25, 25))
        app.processEvents()
        print(json.dumps(done), flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    else:
        app.processEvents()
        win.session.playhead.frame = 30
        app.processEvents()
        pts = np.stack(ctrl._overlays[0].clicks.getData(), -1).tolist()
        print(json.dumps({"state": p2.doc.snapshot(), "recovered": p2.doc.recovered, "drawn": pts,
                          "modified": win.isWindowModified(), "lane": bool(win.session.annotated[30, 0])}))
""")


def _run(root, mode):
    code = _APP % {"repo": str(REPO), "tests": str(REPO / "tests"), "root": str(root)}
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-c", code, mode], capture_output=True, text=True, timeout=300, env=env)


def test_kill_9_then_reopen_restores_the_work(tmp_path):
    r = _run(tmp_path, "edit")
    assert r.returncode == -signal.SIGKILL, r.stderr[-3000:]
    before = json.loads(r.stdout.strip().splitlines()[-1])
    assert len(before["annotations"]) == 3 and len(before["verdicts"]) == 1
    r2 = _run(tmp_path, "check")
    assert r2.returncode == 0, r2.stderr[-3000:]
    after = json.loads(r2.stdout.strip().splitlines()[-1])
    assert after["state"] == before  # every click and the verdict; the unfinished drag is lost
    assert after["recovered"] == 4 and after["modified"] and after["lane"]
    x, y = before["annotations"][0][4]
    assert any(abs(px - 0.5 - x) < 1e-9 and abs(py - 0.5 - y) < 1e-9 for px, py in after["drawn"])


_STALE = textwrap.dedent("""
    import sys
    sys.path[:0] = [%(repo)r, %(tests)r]
    from pop3d.synth.builder import walking_sequence
    from PySide6 import QtWidgets
    from app.main_window import MainWindow
    from pop3d.state.session import Session

    app = QtWidgets.QApplication([])
    win = MainWindow(Session(walking_sequence()), vtk=False)
    p2 = win.add_tools(workspace=%(root)r)
    print(p2.doc.notice)
    print(win.statusBar().currentMessage())
    print(len(p2.doc.annotations), p2.doc.verdicts.get(30, p2.doc.verdicts.birds[1], "bp"))
""")


def test_a_screenshot_or_test_run_sets_a_stale_journal_aside_and_says_so(tmp_path):
    r = _run(tmp_path, "edit")  # clicks and a verdict, then kill -9: the journal holds them
    assert r.returncode == -signal.SIGKILL, r.stderr[-3000:]
    verdicts = tmp_path / "QA" / "verdicts.csv"
    verdicts.write_text(verdicts.read_text() + "31,100_0107,hd,accept,added on disk\n")
    code = _STALE % {"repo": str(REPO), "tests": str(REPO / "tests"), "root": str(tmp_path)}
    env = dict(os.environ, POP3D_NONINTERACTIVE="1")
    r2 = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert r2.returncode == 0, r2.stderr[-3000:]
    notice, status, state = r2.stdout.strip().splitlines()[-3:]
    assert "set aside" in notice and status == notice  # one line, shown in the status bar
    assert state.startswith("0 ")  # the unsaved clicks are in the dated copy, not over the files
    assert list((tmp_path / "autosave").glob("*.set-aside-*.jsonl"))


def test_the_stale_journal_dialog_offers_restore_merge_and_set_aside(tmp_path):
    code = textwrap.dedent("""
        import sys
        sys.path[:0] = [%(repo)r]
        from PySide6 import QtCore, QtWidgets
        from app.stale_journal_dialog import ask_stale_journal
        from pop3d.review.document import EditDocument
        from pop3d.species import default_species

        app = QtWidgets.QApplication([])
        doc = EditDocument(%(root)r, "T", ["Cam1"], ["452_0107"], default_species())
        def press():
            box = app.activeModalWidget()
            print(box.text())
            print(sorted(b.text() for b in box.buttons()))
            next(b for b in box.buttons() if b.text() == "Merge").click()
        QtCore.QTimer.singleShot(300, press)
        print(ask_stale_journal(None)(doc, ["verdicts"]))
    """) % {"repo": str(REPO), "root": str(tmp_path)}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    text, buttons, choice = r.stdout.strip().splitlines()[-3:]
    assert "verdicts.csv" in text and buttons == "['Merge', 'Restore over', 'Set aside']" and choice == "merge"
