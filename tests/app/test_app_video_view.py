"""VideoView on its own: decoded frames match the Playhead, stale frames are dropped,
full resolution when zoomed in and paused, overlays do not move between decode sizes."""

import numpy as np
import pytest
from PySide6 import QtCore

from app.frame_source import FrameSource, view_size_for
from app.video_view import VideoView
from app_fixtures import write_test_videos
from pop3d.synth.builder import walking_sequence
from pop3d.state.session import Session
from pop3d.video.testvideo import read_barcode

pytestmark = [pytest.mark.gui, pytest.mark.video]


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    return write_test_videos(tmp_path_factory.mktemp("vv"), 40, (320, 180))


@pytest.fixture
def view(qtbot, videos):
    seq = walking_sequence(n_frames=40)
    session = Session(seq)
    src = FrameSource(videos[1], camera=1, max_width=160)  # decodes at 160x90, full is 320x180
    v = VideoView(session, 1, src)
    qtbot.addWidget(v)
    v.resize(640, 400)
    v.show()
    qtbot.waitExposed(v)
    yield v
    v.detach()
    src.close()


def test_view_size_for():
    assert view_size_for((3840, 2160)) == (960, 540)
    assert view_size_for((640, 360)) == (640, 360)
    assert view_size_for((1000, 751), 500) == (500, 376)


def test_frames_follow_the_playhead(view, qtbot):
    ph = view.session.playhead
    for f in (0, 25, 26, 19, 20, 21, 39):  # Cam2's video drops a camera frame before 20
        ph.frame = f
        qtbot.waitUntil(lambda: view.shown_frame == f, timeout=15000)
        assert read_barcode(view.image) == f
        assert view.image.shape[:2] == (90, 160)


def test_burst_of_seeks_settles_on_the_last(view, qtbot):
    ph = view.session.playhead
    shown = []
    view.shown.connect(lambda cam, f: shown.append((f, read_barcode(view.image))))
    for f in range(3, 37, 3):
        ph.frame = f
    qtbot.waitUntil(lambda: view.shown_frame == 36, timeout=15000)
    assert all(f == code for f, code in shown)
    assert read_barcode(view.image) == 36


def test_full_resolution_when_zoomed_and_paused(view, qtbot):
    ph = view.session.playhead
    ph.frame = 12
    qtbot.waitUntil(lambda: view.shown_frame == 12, timeout=15000)
    before = view.overlay_points("keypoints")
    view.vb.setRange(QtCore.QRectF(100, 50, 80, 45), padding=0)  # 4x zoom
    qtbot.waitUntil(lambda: view.full_res, timeout=15000)
    assert view.image.shape[:2] == (180, 320) and read_barcode(view.image) == 12
    assert np.array_equal(view.overlay_points("keypoints"), before)  # overlays do not move
    view.set_paused(False)
    ph.frame = 13
    qtbot.waitUntil(lambda: view.shown_frame == 13, timeout=15000)
    assert not view.full_res and view.image.shape[:2] == (90, 160)


def test_proxies_are_made_in_the_background_and_used(qtbot, tmp_path):
    """Videos wider than 960 px get a 960 px proxy; the views switch to it, frame-exact."""
    from app.main_window import MainWindow

    seq = walking_sequence(n_frames=16, size=(1280, 720))
    seq.video_paths = write_test_videos(tmp_path / "videos", 16, (1280, 720))
    session = Session(seq, workspace_root=tmp_path / "ws")
    win = MainWindow(session, vtk=False, vtk_reason="not needed")
    qtbot.addWidget(win)
    win.show()
    try:
        assert win.proxies is not None
        with qtbot.waitSignal(win.proxies.finished, timeout=120000):
            pass
        qtbot.waitUntil(lambda: all(s.path.parent == tmp_path / "ws" / "proxies" for s in win.sources),
                        timeout=5000)
        for f in (9, 3):
            session.playhead.frame = f
            qtbot.waitUntil(lambda: win.grid.all_shown(f) and all(
                v.image is not None and v.image.shape[1] <= 960 for v in win.grid.views),
                timeout=20000)
            assert [read_barcode(v.image) for v in win.grid.views] == [f] * 4
            assert all(s.size == (960, 540) for s in win.sources)  # the proxy files
    finally:
        win.close()
    assert len(list((tmp_path / "ws" / "proxies").glob("*.mp4"))) == 4


def test_decodes_at_the_size_it_is_shown(qtbot, videos):
    seq = walking_sequence(n_frames=40)
    session = Session(seq)
    src = FrameSource(videos[0], camera=0, max_width=320)
    v = VideoView(session, 0, src)
    qtbot.addWidget(v)
    v.resize(640, 400)
    v.show()
    try:
        session.playhead.frame = 7
        qtbot.waitUntil(lambda: v.shown_frame == 7 and v.image.shape[1] == 320, timeout=15000)
        drawn = v.overlay_points("keypoints")
        v.resize(200, 150)
        qtbot.waitUntil(lambda: v.image.shape[1] < 220, timeout=15000)
        assert v.shown_frame == 7 and read_barcode(v.image) == 7
        assert np.array_equal(v.overlay_points("keypoints"), drawn)  # scene units do not change
    finally:
        v.detach()
        src.close()
