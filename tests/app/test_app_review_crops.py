"""Review crops at full resolution in the shipped window, on videos LARGER than their proxies.

The session is synthetic at 1920x1080 with 960x540 playback proxies in its workspace, so
the views play the proxies while the review crops must come from the originals: a crop
taken from ``view.image`` (or the proxy) has half the pixels and fails these tests.
"""

import time

import numpy as np
import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from app.review_panel import PREFETCH_AHEAD

pytestmark = pytest.mark.gui

FULL, PROXY = (1920, 1080), (960, 540)


@pytest.fixture(scope="module")
def big_session_dir(tmp_path_factory):
    """A 2-bird, 1 s synthetic sequence at 1920x1080 with its 960x540 proxies made."""
    from pop3d import read_sequence
    from pop3d.io.dataset import resolve_sequence_dir
    from pop3d.synth import synthesize
    from pop3d.video.proxy import make_proxies
    from pop3d.workspace import Workspace

    root = tmp_path_factory.mktemp("big")
    synthesize(root, birds=2, seconds=1, seed=4, resolution=FULL, progress=False)
    seq_dir = resolve_sequence_dir(root)
    seq = read_sequence(seq_dir)
    make_proxies(seq.video_paths, Workspace(seq.path).root / "proxies", 960, threads=1)
    return seq_dir


def _flags(session):
    """Four flags of bird 0 on frames where its box is inside every camera."""
    from pop3d.state.session import Flags

    box = session.bbox[:, :, 0]
    ok = np.flatnonzero(np.isfinite(box).all(-1).all(0) & (box[..., 2:] > 20).all(-1).all(0))
    frames = ok[np.linspace(0, len(ok) - 1, 5).astype(int)][:5]
    n = len(frames)
    return Flags(frames.astype(np.int64), np.zeros(n, np.int64), np.full(n, -1, np.int64),
                 np.array(["fit_residual"] * n, object), np.linspace(1, 2, n))


@pytest.fixture(scope="module")
def review(qapp, big_session_dir, vtk_gl):
    """The shipped window (app.__main__.build_window) on the big session, Review dock open."""
    from app.__main__ import build_window
    from app.gl_check import configure_vtk
    from pop3d.state.session import Session

    session = Session.open(big_session_dir, predictions=False)
    session.set_flags(_flags(session))
    vtk_ok, reason = configure_vtk()
    win = build_window(session, (1800, 1000), 0, vtk_ok, reason)
    win.tools.show_docks(True)
    win.tools.review_dock.raise_()
    win.tools.review_panel.reload()
    t0 = time.monotonic()
    while not win.grid.all_shown(0) and time.monotonic() - t0 < 60:
        qapp.processEvents()
    yield win
    win.close()
    qapp.processEvents()


def _wait_full(qtbot, rp, timeout=30000):
    qtbot.waitUntil(lambda: rp.side.resolution == "full", timeout=timeout)


def test_views_play_proxies_smaller_than_the_originals(review):
    for s in review.sources:
        assert s.original is not None and s.path != s.original  # the proxy plays
        assert s.size == PROXY and s.decoded_size[0] <= PROXY[0]
    assert review.session.cameras[0].size == FULL


def test_crop_is_full_resolution_and_not_an_upscaled_proxy(qtbot, review):
    import cv2

    from pop3d.video.crops import crop_bounds
    from pop3d.video.reader import VideoReader

    rp, s = review.tools.review_panel, review.session
    rp.camera_box.setCurrentIndex(1)
    rp.select_row(2)
    frame = rp.key()[0]
    _wait_full(qtbot, rp)
    crop = rp.side.crop
    box = s.bbox[1, frame, 0]
    x0, y0, x1, y1 = crop_bounds(box, FULL)
    assert (crop.camera, crop.frame, crop.x0, crop.y0) == (1, frame, x0, y0)
    assert (crop.width, crop.height) == (x1 - x0, y1 - y0)  # source pixels, not proxy pixels
    assert crop.width > box[2] and crop.width >= 0.9 * (box[2] + 0.5 * max(box[2:]))
    shown = rp.side.images[0].image
    assert shown.shape[:2] == (y1 - y0, x1 - x0)
    with VideoReader(s.sequence.video_paths[1]) as r:
        exact = r.read(frame)[y0:y1, x0:x1]
    assert np.array_equal(shown, exact)  # the exact frame, at the original's resolution
    with VideoReader(review.sources[1].path) as r:  # the same rectangle from the proxy, upscaled
        px = r.read(frame)
    sx = PROXY[0] / FULL[0]
    p0, p1 = int(x0 * sx), int(np.ceil(x1 * sx))
    q0, q1 = int(y0 * sx), int(np.ceil(y1 * sx))
    up = cv2.resize(px[q0:q1, p0:p1], (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
    diff = np.abs(up.astype(int) - exact.astype(int)).mean()
    assert diff > 2.0, diff  # the full-resolution crop carries detail the proxy lost
    assert "full resolution 1920x1080" in rp.side.label.text()


def test_proxy_crop_first_then_replaced_by_full(qtbot, review):
    rp, win = review.tools.review_panel, review
    rp.camera_box.setCurrentIndex(0)
    frame = rp.key(3)[0]
    win.session.playhead.frame = frame  # the playback frame is on screen first
    qtbot.waitUntil(lambda: win.grid.all_shown(frame), timeout=30000)
    rp._prefetcher().prefetch([])
    rp.crops.wait_idle(30)
    rp.crops.clear()  # nothing decoded: the crop must be made now
    rp.select_row(3)
    assert rp.side.resolution == "proxy"  # at once, from the proxy frame
    assert rp.side.images[0].image.shape[:2] == win.grid.views[0].image.shape[:2]
    assert "proxy" in rp.side.label.text()
    _wait_full(qtbot, rp)
    assert rp.side.crop.frame == frame and rp.side.crop.camera == 0


def test_prefetch_fills_the_next_flags_and_arriving_is_instant(qtbot, review):
    from pop3d.video.crops import crop_key

    rp, s = review.tools.review_panel, review.session
    rp.camera_box.setCurrentIndex(2)
    rp.select_row(0)
    nxt = [rp.key(r)[0] for r in range(1, 1 + PREFETCH_AHEAD) if r < len(rp.rows)]
    want = [crop_key(2, f, s.bbox[2, f, 0]) for f in nxt]
    qtbot.waitUntil(lambda: all(k in rp.crops.cached() for k in want), timeout=60000)
    decoded = rp.crops.decoded
    t0 = time.perf_counter()
    rp.select_row(1)
    while rp.side.resolution != "full":
        QtCore.QCoreApplication.processEvents()
        assert time.perf_counter() - t0 < 5
    assert time.perf_counter() - t0 <= 0.5
    assert rp.side.crop.frame == nxt[0] and rp.side.crop.camera == 2
    assert rp.crops.decoded >= decoded  # a cache hit, nothing waited for


def test_zoom_buttons_and_wheel_change_the_crop_scale(qtbot, review):
    rp = review.tools.review_panel
    rp.select_row(1)
    _wait_full(qtbot, rp)
    side = rp.side
    side.fit()
    z0, s0 = side.zoom(), side.source_pixels_per_screen_pixel()
    assert z0 == pytest.approx(1.0, rel=0.1)
    side.zoom_buttons["in"].click()
    assert side.zoom() == pytest.approx(1.5 * z0, rel=0.05)
    assert side.source_pixels_per_screen_pixel() < s0
    vb_range = side.boxes[1].viewRange()  # the prediction pane follows
    assert np.allclose(vb_range, side.boxes[0].viewRange(), atol=2.0)  # same region (aspect-locked panes)
    side.zoom_buttons["out"].click()
    side.zoom_buttons["out"].click()
    assert side.zoom() == pytest.approx(z0 / 1.5, rel=0.05)
    view = side.plots
    pos = QtCore.QPointF(side.boxes[0].mapViewToDevice(side.boxes[0].viewRect().center()))
    before = side.zoom()
    ev = QtGui.QWheelEvent(pos, view.mapToGlobal(pos), QtCore.QPoint(0, 0), QtCore.QPoint(0, 240),
                           QtCore.Qt.MouseButton.NoButton, QtCore.Qt.KeyboardModifier.NoModifier,
                           QtCore.Qt.ScrollPhase.NoScrollPhase, False)
    QtWidgets.QApplication.sendEvent(view.viewport(), ev)
    assert side.zoom() > before * 1.05  # the wheel zooms in
    side.zoom_buttons["fit"].click()
    assert side.zoom() == pytest.approx(1.0, rel=0.1)


def test_a_bird_without_a_box_shows_the_whole_proxy_frame_and_says_why(qtbot):
    from app.review_crop import ReviewCrops

    side = ReviewCrops()
    qtbot.addWidget(side)
    proxy = np.zeros((270, 480, 3), np.uint8)
    side.show_crop((0, 3, None), FULL, None, np.full((2, 2), np.nan), None, (200, 40, 40), proxy_image=proxy)
    assert side.resolution == "proxy" and "no box" in side.label.text()
    (x0, x1), (y0, y1) = side.boxes[0].viewRange()
    assert x1 - x0 >= FULL[0] * 0.95 or y1 - y0 >= FULL[1] * 0.95  # the whole frame is in view


def test_a_failed_full_resolution_decode_is_said_not_loading(qtbot):
    from app.review_crop import ReviewCrops

    side = ReviewCrops()
    qtbot.addWidget(side)
    proxy = np.zeros((270, 480, 3), np.uint8)
    side.show_crop((0, 3, (10.0, 10.0, 50.0, 50.0)), FULL, np.array([10.0, 10, 50, 50]), None, None, (200, 40, 40),
                   proxy_image=proxy, failed="Cam1.mp4: cannot open video")
    assert side.resolution == "proxy"
    assert "unavailable: Cam1.mp4: cannot open video" in side.label.text() and "loading" not in side.label.text()


def test_screenshot_of_review_with_a_flagged_frame(qtbot, review, tmp_path):
    """The window with a flagged frame under review (DESK_REVIEW_SHOTS=folder keeps the PNGs)."""
    import os

    rp = review.tools.review_panel
    qtbot.waitUntil(lambda: review.session.predictions is not None, timeout=60000)  # read in the background
    rp.camera_box.setCurrentIndex(0)
    rp.select_row(2)
    _wait_full(qtbot, rp)
    assert len(rp.side.points[1].getData()[0]) > 0  # the detector's points are drawn on the right
    rp.side.zoom_by(1.5)
    qtbot.waitUntil(lambda: review.grid.all_shown(rp.key()[0]), timeout=30000)
    out = os.environ.get("DESK_REVIEW_SHOTS")
    path = review.save_screenshot((os.path.join(out, "desk-review-flag.png")) if out else tmp_path / "r.png")
    img = QtGui.QImage(str(path))
    assert img.width() >= 1800 and not img.isNull()
    crop = rp.side.grab().toImage()
    if out:
        crop.save(os.path.join(out, "desk-review-crops.png"))
    assert crop.width() > 200
