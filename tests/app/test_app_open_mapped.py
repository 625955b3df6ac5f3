"""pop3d-app on a workspace after ``pop3d run``: the propagation is memory-mapped, checked later.

The first frame shows the propagated points read lazily (pages touched by the views), the same
as an eager read; a damaged file is found by the loader thread's CRC-32 check and shown in the
status bar in one line naming the file; a truncated one is refused at open (published points).
"""

import numpy as np
import pytest

from app_fixtures import app_synth_root  # noqa: F401
from pop3d.io.dataset import read_sequence
from pop3d.pipeline.propagate import Propagation
from pop3d.workspace import Workspace

pytestmark = [pytest.mark.gui, pytest.mark.video]


def _write_propagation(root, folder):
    """A propagation file as ``pop3d run`` writes it (every frame, the sequence's order), points moved."""
    seq = read_sequence(root)
    frames = np.arange(seq.n_frames)
    p2 = seq.points2d + 1.5  # px: unlike the published points, so the views show which they draw
    prop = Propagation(list(seq.birds), list(seq.point_names), frames, seq.points3d + 10.0, p2,
                       np.isfinite(p2).all(-1), seq.bbox)
    ws = Workspace(seq.path, folder)
    return ws.write_propagation(prop, seq.camera_names), p2


def _window(session, qtbot, monkeypatch):
    from app.__main__ import build_window

    monkeypatch.setenv("POP3D_NONINTERACTIVE", "1")
    win = build_window(session, (1200, 800), 0, vtk_ok=False, vtk_reason="not needed here")
    qtbot.addWidget(win)
    return win


def _keypoints(win, qtbot, frame=0):
    win.session.playhead.frame = frame
    qtbot.waitUntil(lambda: bool(win.grid.all_shown(frame) and len(win.grid.views[0].overlay_points("keypoints"))),
                    timeout=20000)
    return win.grid.views[0].overlay_points("keypoints") - 0.5  # OpenCV px


def _mapped(arr) -> bool:
    while arr is not None:
        if isinstance(arr, np.memmap):
            return True
        arr = arr.base
    return False


def test_the_first_frame_from_a_mapped_propagation_equals_an_eager_read(app_synth_root, qtbot, monkeypatch,
                                                                        tmp_path):
    from pop3d.state.session import Session

    path, p2 = _write_propagation(app_synth_root, tmp_path / "ws")
    eager = Session.open(app_synth_root, workspace=tmp_path / "ws", predictions=False)
    session = Session.open(app_synth_root, workspace=tmp_path / "ws", predictions=False, background=True,
                           start_loading=False)
    assert _mapped(session.points2d) and _mapped(session.points3d) and not _mapped(eager.points2d)
    assert session.problems == [] and session.loading.checking and not session.loading.finished
    np.testing.assert_array_equal(session.points2d, eager.points2d)
    edit = session.points2d[:, 3, 0] + 7.0  # an edit before the CRC check: copy-on-write, the file keeps its bytes
    session.set_bird_points(3, 0, session.points3d[3, 0], edit)
    win = _window(session, qtbot, monkeypatch)
    try:
        drawn, want = _keypoints(win, qtbot), _keypoints_of(eager, 0)
        assert len(drawn) == len(want) > 0 and np.abs(drawn - want).max() < 0.05
        qtbot.waitUntil(lambda: not win.tables_loading(), timeout=30000)  # the CRC check ran after the frame
        assert session.loading.damaged is None and not session.loading.checking
        qtbot.waitUntil(win.is_settled, timeout=20000)
        assert not win.load_status.isVisible()
        np.testing.assert_array_equal(session.points2d[:, 3, 0], edit)
        assert Session.open(app_synth_root, workspace=tmp_path / "ws", predictions=False).points2d[0, 3, 0, 0, 0] \
            == p2[0, 3, 0, 0, 0]
    finally:
        win.close()


def _keypoints_of(session, frame):
    kp = ~session.species.point_is_marker
    want = session.points2d[0, frame][:, kp].reshape(-1, 2)
    return want[np.isfinite(want).all(-1)]


def _damage(path, member="points2d.npy"):
    """Flip one byte in the middle of ``member``'s data (the zip directory stays intact)."""
    import zipfile

    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    raw = bytearray(path.read_bytes())
    at = info.header_offset + 30 + len(info.filename) + info.file_size // 2 + 64
    raw[at] ^= 0x5A
    path.write_bytes(bytes(raw))


def test_a_damaged_propagation_is_shown_in_the_status_bar(app_synth_root, qtbot, monkeypatch, tmp_path):
    from pop3d.state.session import Session

    path, _ = _write_propagation(app_synth_root, tmp_path / "ws")
    _damage(path)
    eager = Session.open(app_synth_root, workspace=tmp_path / "ws", predictions=False)
    assert any(path.name in p and "points2d.npy: CRC-32 mismatch" in p for p in eager.problems)  # at open
    session = Session.open(app_synth_root, workspace=tmp_path / "ws", predictions=False, background=True,
                           start_loading=False)
    assert session.problems == []  # mapped: the check comes later
    win = _window(session, qtbot, monkeypatch)
    try:
        assert len(_keypoints(win, qtbot)) > 0
        qtbot.waitUntil(lambda: not win.tables_loading(), timeout=30000)
        text = win.load_status.label.text()
        assert "\n" not in text and str(path) in text and "points2d.npy: CRC-32 mismatch" in text
        assert win.load_status.isVisible() and not win.load_status.cancel_button.isVisible()
        assert session.loading.damaged == text
        assert any("CRC-32 mismatch" in p for p in session.sequence.problems)
        qtbot.waitUntil(win.is_settled, timeout=20000)
    finally:
        win.close()


def test_a_truncated_propagation_is_refused_at_open(app_synth_root, tmp_path):
    from pop3d.state.session import Session

    path, _ = _write_propagation(app_synth_root, tmp_path / "ws")
    path.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    session = Session.open(app_synth_root, workspace=tmp_path / "ws", predictions=False, background=True,
                           start_loading=False)
    assert len(session.problems) == 1 and str(path) in session.problems[0]
    assert "showing the published points" in session.problems[0]
    assert not _mapped(session.points2d) and session.loader.jobs  # the published tables are loaded instead


def test_a_propagation_rewritten_while_mapped_is_reloaded(app_synth_root, tmp_path):
    """``pop3d run`` again while the app shows a mapped file: replaced by rename, polled, laid in."""
    import os

    from pop3d.state.session import Session

    path, _ = _write_propagation(app_synth_root, tmp_path / "ws")
    session = Session.open(app_synth_root, workspace=tmp_path / "ws", predictions=False, background=True,
                           start_loading=False)
    seq = read_sequence(app_synth_root)
    newer = Propagation(list(seq.birds), list(seq.point_names), np.arange(seq.n_frames), seq.points3d - 5.0,
                        seq.points2d - 2.0, np.isfinite(seq.points2d).all(-1), seq.bbox)
    Workspace(seq.path, tmp_path / "ws").write_propagation(newer, seq.camera_names)
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a second later, as a later run would be
    assert path.name in {p.name for p in session.poll_workspace()}
    np.testing.assert_array_equal(session.points2d, seq.points2d - 2.0)
    session.start_loading()  # the CRC check of the first file, now replaced: it reads the inode it mapped
    assert session.loader.wait(30)
    assert session.land_tables().damaged is None
    np.testing.assert_array_equal(Session.open(app_synth_root, workspace=tmp_path / "ws",
                                               predictions=False).points2d, seq.points2d - 2.0)


def test_the_load_is_not_over_until_the_status_bar_has_shown_its_end(app_synth_root, qtbot, tmp_path):
    """The loader may finish (its CRC check found the damage) a moment before the window lays
    its end in: until then the window still counts as loading, so nothing reads a stale label."""
    from app.load_status import LoadStatus
    from pop3d.state.session import Session

    path, _ = _write_propagation(app_synth_root, tmp_path / "ws")
    _damage(path)
    session = Session.open(app_synth_root, workspace=tmp_path / "ws", predictions=False, background=True,
                           start_loading=False)
    status = LoadStatus(session)
    qtbot.addWidget(status)
    status.show_state(session.loading)
    session.start_loading()
    assert session.loader.wait(30) and session.loading.finished  # the loader is done...
    assert status.loading() and "CRC-32 mismatch" not in status.label.text()  # ...the window has not shown it
    status.land()
    assert not status.loading() and str(path) in status.label.text() and "CRC-32 mismatch" in status.label.text()
