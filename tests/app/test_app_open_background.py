"""pop3d-app opens a sequence before its tables are read: first frame at once, overlays as tables land.

The loader is slowed through its real ``reader`` parameter: full reads wait on a gate the
test opens (first-row reads pass), so the window is seen before the tables are complete.
"""

import shutil
import threading
import time

import numpy as np
import pytest

from app_fixtures import app_synth_root  # noqa: F401
from pop3d.io.csvtable import read_table
from pop3d.state.table_loader import HEAD_ROWS

pytestmark = [pytest.mark.gui, pytest.mark.video]


class GatedReader:
    """``read_table`` whose full reads wait until :meth:`open` (first-row reads pass at once)."""

    def __init__(self):
        self.gate = threading.Event()
        self.full_reads = 0

    def open(self):
        self.gate.set()

    def __call__(self, path, max_rows=None):
        if max_rows is None:
            assert self.gate.wait(60), "the test never opened the gate"
            self.full_reads += 1
        return read_table(path, max_rows=max_rows)


def _window(session, qtbot, monkeypatch):
    from app.__main__ import build_window

    monkeypatch.setenv("POP3D_NONINTERACTIVE", "1")  # no saved layout read or written
    win = build_window(session, (1200, 800), 0, vtk_ok=False, vtk_reason="not needed here")
    qtbot.addWidget(win)
    return win


def _keypoints_at(win, qtbot, frame):
    win.session.playhead.frame = frame
    qtbot.waitUntil(lambda: win.grid.all_shown(frame), timeout=20000)
    return win.grid.views[0].overlay_points("keypoints") - 0.5  # OpenCV px


def _drawn(session, cam, frame):
    kp = ~session.species.point_is_marker
    want = session.points2d[cam, frame][:, kp].reshape(-1, 2)
    return want[np.isfinite(want).all(-1)]


def test_first_frame_before_the_tables_then_overlays_as_they_land(app_synth_root, qtbot, monkeypatch):
    from pop3d.state.session import Session

    full = Session.open(app_synth_root)
    reader = GatedReader()
    session = Session.open(app_synth_root, predictions=False, background=True, reader=reader,
                           start_loading=False)  # as pop3d-app opens it: the window starts the load
    assert not session.loader.started
    win = _window(session, qtbot, monkeypatch)
    try:
        drawn = _keypoints_at(win, qtbot, 0)  # the first frame, with its points (first rows read)
        qtbot.waitUntil(lambda: session.loader.started, timeout=10000)  # once the first frame is drawn
        assert win.tables_loading() and reader.full_reads == 0
        assert win.load_status.isVisible() and win.load_status.cancel_button.isVisible()
        assert len(drawn) > 0 and np.abs(drawn - _drawn(full, 0, 0)).max() < 0.05
        late = HEAD_ROWS + 20
        assert len(_keypoints_at(win, qtbot, late)) == 0  # not read yet: nothing drawn, nothing made up
        assert not win.is_settled()
        edit3, edit2 = np.full((len(session.species.point_names), 3), 7.0), full.points2d[:, late, 0] + 3.0
        session.set_bird_points(late, 0, edit3, edit2)  # an edit while loading: kept when its table lands
        reader.open()
        qtbot.waitUntil(lambda: not win.tables_loading(), timeout=60000)
        qtbot.waitUntil(lambda: win.is_settled(), timeout=20000)
        assert not win.load_status.isVisible()
        np.testing.assert_array_equal(session.points3d[late, 0], edit3)
        np.testing.assert_array_equal(session.points2d[:, late, 0], edit2)
        np.testing.assert_array_equal(session.points2d[:, late, 1], full.points2d[:, late, 1])
        np.testing.assert_array_equal(session.points3d[:late], full.points3d[:late])
        np.testing.assert_array_equal(session.bbox, full.bbox)
        frame = late + 10
        drawn = _keypoints_at(win, qtbot, frame)
        assert len(drawn) > 0 and np.abs(drawn - _drawn(full, 0, frame)).max() < 0.05
        assert reader.full_reads == len(session.loader.jobs)
    finally:
        reader.open()
        win.close()


def test_closing_during_the_load_does_not_wait_for_it(app_synth_root, qtbot, monkeypatch):
    from pop3d.state.session import Session

    reader = GatedReader()
    session = Session.open(app_synth_root, predictions=False, background=True, reader=reader, workers=1)
    win = _window(session, qtbot, monkeypatch)
    qtbot.waitUntil(lambda: win.grid.all_shown(0), timeout=20000)
    t = time.perf_counter()
    win.close()  # the reader is blocked in its first table: the close must not wait for it
    assert time.perf_counter() - t < 5.0
    assert session.loader.state.cancelled
    reader.open()
    assert session.loader.wait(30)  # the table being read finishes, the others never start
    assert reader.full_reads == 1 < len(session.loader.jobs)


def test_a_bad_table_is_shown_in_the_status_bar(app_synth_root, qtbot, monkeypatch, tmp_path):
    from pop3d.io.dataset import resolve_sequence_dir
    from pop3d.state.session import Session

    root = tmp_path / "root"
    shutil.copytree(app_synth_root, root, ignore=shutil.ignore_patterns("*.mp4", "POP3DAP_Data"))
    seq = resolve_sequence_dir(root)
    box = next((seq / "Annotation").glob("*-Cam2-BBox.csv"))
    lines = box.read_text().splitlines(keepends=True)
    cells = lines[100].split(",")
    cells[3] = "oops"
    lines[100] = ",".join(cells)
    box.write_text("".join(lines))
    session = Session.open(root, predictions=False, background=True)
    win = _window(session, qtbot, monkeypatch)
    try:
        qtbot.waitUntil(lambda: not win.tables_loading(), timeout=60000)
        text = win.load_status.label.text()
        assert box.name in text and "line 101" in text and "oops" in text
        assert win.load_status.isVisible() and not win.load_status.cancel_button.isVisible()
        assert box.name in session.loading.error
        qtbot.waitUntil(win.is_settled, timeout=20000)  # the load is over: screenshots need not wait for ever
    finally:
        win.close()
