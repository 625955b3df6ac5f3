"""Drive the real window like a user: every panel stays on one frame, overlays and 3D are right.

The videos carry their frame number as a barcode (B-frames, start time 1.5 s,
29.97 fps, one dropped camera frame in Cam2), so "the same frame" is checked
on the decoded pixels, not on what the app believes.
"""

import numpy as np
import pytest
from PySide6 import QtCore, QtGui

from app.colors import LANE_COLORS, bird_color
from pop3d.state.flag_cursor import flag_centres
from pop3d.video.testvideo import read_barcode

pytestmark = pytest.mark.gui
Qt = QtCore.Qt


def _settle(qtbot, win, frame):
    try:
        qtbot.waitUntil(lambda: win.session.playhead.frame == frame and win.is_settled(), timeout=20000)
    except Exception:
        raise AssertionError(f"not settled on {frame}: {win.frames_shown()}") from None


def _seek(qtbot, win, frame):
    win.session.playhead.frame = frame
    _settle(qtbot, win, frame)


def _check_all_on(win, frame):
    shown = win.frames_shown()
    assert set(shown.values()) == {frame}, shown
    assert [read_barcode(v.image) for v in win.grid.views] == [frame] * 4


def _focus(qtbot, win):
    win.activateWindow()
    win.grid.views[0].setFocus()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)


@pytest.mark.parametrize("frames", [[37, 3, 59, 0], [21, 20, 19, 18, 48, 12]])
def test_seek_keeps_all_panels_on_the_frame(app_window, qtbot, frames):
    for f in frames:
        _seek(qtbot, app_window, f)
        _check_all_on(app_window, f)


def test_step_shortcuts(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 10)
    _focus(qtbot, win)
    for key, mod, expect in [(Qt.Key.Key_Right, Qt.KeyboardModifier.NoModifier, 11),
                             (Qt.Key.Key_Right, Qt.KeyboardModifier.ShiftModifier, 21),
                             (Qt.Key.Key_Left, Qt.KeyboardModifier.NoModifier, 20),
                             (Qt.Key.Key_Left, Qt.KeyboardModifier.ShiftModifier, 10),
                             (Qt.Key.Key_End, Qt.KeyboardModifier.NoModifier, 59),
                             (Qt.Key.Key_Home, Qt.KeyboardModifier.NoModifier, 0)]:
        qtbot.keyClick(win.grid.views[0], key, mod)
        _settle(qtbot, win, expect)
        _check_all_on(win, expect)


def test_flag_jumps(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 7)
    _focus(qtbot, win)
    qtbot.keyClick(win.grid.views[0], Qt.Key.Key_PageDown)
    _settle(qtbot, win, 30)
    qtbot.keyClick(win.grid.views[0], Qt.Key.Key_PageUp)
    _settle(qtbot, win, 6)
    _check_all_on(win, 6)


def test_play_shows_matching_frames(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 40)
    seen = []

    def record(cam, frame):
        seen.append((cam, frame, read_barcode(win.grid.views[cam].image)))

    win.grid.frame_shown.connect(record)
    try:
        win.transport.play(True)
        qtbot.waitUntil(lambda: win.session.playhead.frame >= 50, timeout=20000)
        win.transport.play(False)
        _settle(qtbot, win, win.session.playhead.frame)
    finally:
        win.grid.frame_shown.disconnect(record)
    assert not win.transport.playing
    assert all(f == code for _, f, code in seen), seen
    assert len({f for _, f, _ in seen}) >= 5
    _check_all_on(win, win.session.playhead.frame)


def test_spinbox_and_slider_drive_the_playhead(app_window, qtbot):
    win = app_window
    win.transport._spin.setValue(33)
    _settle(qtbot, win, 33)
    assert win.transport._slider.value() == 33
    win.transport._slider.setValue(44)
    _settle(qtbot, win, 44)
    assert win.transport._spin.value() == 44
    _check_all_on(win, 44)


def test_timeline_click_and_drag_seek(app_window, qtbot):
    win, tl = app_window, app_window.timeline
    tl.show_range(0, 59)
    _seek(qtbot, win, 0)

    def widget_pos(frame):
        p = tl.getViewBox().mapViewToScene(QtCore.QPointF(frame, 0.5))
        return tl.mapFromScene(p)

    qtbot.mouseClick(tl.viewport(), Qt.MouseButton.LeftButton, pos=widget_pos(33))
    _settle(qtbot, win, 33)
    _check_all_on(win, 33)
    qtbot.mousePress(tl.viewport(), Qt.MouseButton.LeftButton, pos=widget_pos(10))
    for f in (12, 16, 22):
        qtbot.mouseMove(tl.viewport(), pos=widget_pos(f))
    qtbot.mouseRelease(tl.viewport(), Qt.MouseButton.LeftButton, pos=widget_pos(22))
    _settle(qtbot, win, 22)
    _check_all_on(win, 22)


def test_timeline_shows_flags_and_gaps(app_window, qtbot):
    win, tl = app_window, app_window.timeline
    tl.show_range(0, 59)
    _seek(qtbot, win, 0)
    img = tl.grab().toImage()
    names = tl.lanes.names

    def color(frame, lane):
        p = tl.mapFromScene(tl.getViewBox().mapViewToScene(QtCore.QPointF(frame, names.index(lane) + 0.5)))
        c = img.pixelColor(p)
        return c.red(), c.green(), c.blue()

    assert color(30, "101_0107 flags") == bird_color(1)
    assert color(5, "100_0107 flags") == bird_color(0)
    assert color(12, "101_0107 gaps") == LANE_COLORS["gaps"]
    assert color(20, "101_0107 flags") != bird_color(1)
    assert color(12, "100_0107 gaps") != LANE_COLORS["gaps"]


def test_overlays_sit_on_the_points(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 25)
    seq = win.session.sequence
    kp = ~seq.species.point_is_marker
    for c, view in enumerate(win.grid.views):
        want = seq.points2d[c, 25][:, kp].reshape(-1, 2)
        want = want[np.isfinite(want).all(1)]
        got = view.overlay_points("keypoints") - 0.5  # scene -> OpenCV px
        assert got.shape == want.shape
        assert np.abs(got - want).max() < 0.05
        # the decoded image spans the original image: its pixel (0, 0) centre is OpenCV (0, 0)
        h, w = view.image.shape[:2]
        centre = view.image_item.mapToParent(QtCore.QPointF(0.5, 0.5))
        sx, sy = view.cam.size[0] / w, view.cam.size[1] / h
        assert abs((centre.x() - 0.5) - ((0 + 0.5) * sx - 0.5)) < 0.05
        assert abs((centre.y() - 0.5) - ((0 + 0.5) * sy - 0.5)) < 0.05


def test_overlay_toggle(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 26)
    act = next(a for a in win._view_actions if a.text() == "Show keypoints")
    act.setChecked(False)
    assert all(len(v.overlay_points("keypoints")) == 0 for v in win.grid.views)
    act.setChecked(True)
    assert all(len(v.overlay_points("keypoints")) > 0 for v in win.grid.views)


def test_vtk_beak_lands_on_its_bird_colour(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 15)
    scene = win.scene
    img = scene.grab_image()
    assert img.mean() > 5  # not black
    seq = win.session.sequence
    beak = seq.species.point_index("hd_beak")
    px = scene.world_to_pixel(seq.points3d[15, :, beak])
    for b, (x, y) in enumerate(px):
        x, y = int(round(x)), int(round(y))
        patch = img[y - 1:y + 2, x - 1:x + 2].reshape(-1, 3)
        assert (patch == bird_color(b)).all(1).any(), (b, patch)


def test_vtk_image_changes_between_frames(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 2)
    a = win.scene.grab_image()
    _seek(qtbot, win, 42)
    b = win.scene.grab_image()
    assert a.shape == b.shape
    assert (a != b).any(-1).sum() > 20


def test_vtk_click_selects_bird_everywhere(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 15)
    win.session.select_bird(None)
    scene = win.scene
    seq = win.session.sequence
    x, y = scene.world_to_pixel(seq.points3d[15, 1, seq.species.point_index("hd_beak")][None])[0]
    h = scene.render_window.GetSize()[1]
    assert scene.pick(int(round(x)), int(round(h - 1 - y))) == 1
    assert win.session.selected_bird == 1
    assert "101_0107" in win._status.text()
    win.session.select_bird(None)


def test_follow_selected_bird_zooms_to_its_box(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 20)
    win.session.select_bird(0)
    win.grid.set_follow(True)
    try:
        view = win.grid.views[0]
        (x0, x1), (y0, y1) = view.vb.viewRange()
        bx, by, bw, bh = win.session.bbox[0, 20, 0]
        assert x0 <= bx + 0.5 and x1 >= bx + bw + 0.5
        assert (x1 - x0) < view.cam.size[0]  # zoomed in
    finally:
        win.grid.set_follow(False)
        win.session.select_bird(None)


def test_maximise_and_restore(app_window, qtbot):
    win = app_window
    view = win.grid.views[2]
    qtbot.mouseDClick(view.viewport(), Qt.MouseButton.LeftButton)
    assert win.grid.maximised == 2
    assert [v.isVisible() for v in win.grid.views] == [False, False, True, False]
    win.grid.toggle_maximise(2)
    assert all(v.isVisible() for v in win.grid.views)


def test_help_lists_shortcuts(app_window, qtbot):
    win = app_window
    win.show_help()
    text = win._help_box.text()
    win._help_box.close()
    for s in ("Space", "Shift+Right", "PgDown", "Ctrl+G", "Step forward 1 frame", "Next flagged frame",
              "Show keypoints", "F1"):
        assert s in text


def test_screenshot_composites_the_3d_panel(app_window, qtbot, tmp_path):
    win = app_window
    _seek(qtbot, win, 15)
    path = win.save_screenshot(tmp_path / "shot.png")
    shot = QtGui.QImage(str(path)).convertToFormat(QtGui.QImage.Format.Format_RGB888)
    assert shot.width() == win.width() and shot.height() == win.height()
    panel = win.scene.grab_image()
    tl = win.scene.mapTo(win, QtCore.QPoint(0, 0))
    ptr = shot.constBits()
    arr = np.frombuffer(ptr, np.uint8).reshape(shot.height(), shot.bytesPerLine())[:, : 3 * shot.width()]
    arr = arr.reshape(shot.height(), shot.width(), 3)
    crop = arr[tl.y(): tl.y() + panel.shape[0], tl.x(): tl.x() + panel.shape[1]]
    assert crop.shape == panel.shape
    assert np.abs(crop.astype(int) - panel).max() <= 1


def test_data_changed_redraws_overlays_and_3d(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 28)
    s = win.session
    before = win.grid.views[0].overlay_points("keypoints")
    img_before = win.scene.grab_image()
    s.points2d[0, 28] += 5.0
    s.points3d[28] += np.array([0.0, 0.0, 300.0])
    try:
        s.data_changed.emit()
        assert np.allclose(win.grid.views[0].overlay_points("keypoints"), before + 5.0)
        qtbot.waitUntil(lambda: (win.scene.grab_image() != img_before).any(-1).sum() > 20, timeout=10000)
    finally:
        s.points2d[0, 28] -= 5.0
        s.points3d[28] -= np.array([0.0, 0.0, 300.0])
        s.data_changed.emit()
    assert np.allclose(win.grid.views[0].overlay_points("keypoints"), before)


def test_3d_trail_axes_and_error_glyphs(app_window, qtbot):
    win = app_window
    scene = win.scene
    cols = np.array([bird_color(b) for b in range(2)], np.uint8)
    actors, s = scene.actors, win.session
    assert actors.trail(s, 35, scene.trail, cols).GetNumberOfLines() == 2 * 30  # 30 segments per bird
    assert actors.axes(s, 35).GetNumberOfLines() == 2 * 2 * 3  # 2 birds x 2 bodies x 3 axes
    assert actors.axes(s, 12).GetNumberOfLines() == 3 * 3  # bird 2's head has no pose there
    assert len(flag_centres(win.session, 30)) == 1 and len(flag_centres(win.session, 29)) == 0
    _seek(qtbot, win, 30)
    assert actors.actor["flags"].GetMapper().GetInput().GetNumberOfPoints() == 1


def test_selection_thickens_skeleton(app_window, qtbot):
    win = app_window
    _seek(qtbot, win, 8)
    view = win.grid.views[0]
    win.session.select_bird(1)
    try:
        assert view.overlays.birds[1].skeleton.opts["pen"].width() == 2  # thin at 1x: the bird stays visible
        assert view.overlays.birds[0].skeleton.opts["pen"].width() == 1
    finally:
        win.session.select_bird(None)
    assert view.overlays.birds[1].skeleton.opts["pen"].width() == 1


def test_loop_range_speed_and_go_to(app_window, qtbot, monkeypatch):
    from PySide6 import QtWidgets

    win = app_window
    tr, ph = win.transport, win.session.playhead
    _focus(qtbot, win)
    _seek(qtbot, win, 40)
    qtbot.keyClick(win.grid.views[0], Qt.Key.Key_BracketLeft)
    _seek(qtbot, win, 44)
    qtbot.keyClick(win.grid.views[0], Qt.Key.Key_BracketRight)
    assert ph.loop_range == (40, 44)
    qtbot.keyClick(win.grid.views[0], Qt.Key.Key_L)
    assert tr.loop
    qtbot.keyClick(win.grid.views[0], Qt.Key.Key_Plus)
    assert tr.speed == 2.0
    seen = []
    ph.frame_changed.connect(seen.append)
    try:
        qtbot.keyClick(win.grid.views[0], Qt.Key.Key_Space)
        assert tr.playing
        qtbot.waitUntil(lambda: 40 in seen and len(seen) >= 8, timeout=20000)
        qtbot.keyClick(win.grid.views[0], Qt.Key.Key_Space)
        assert not tr.playing
    finally:
        ph.frame_changed.disconnect(seen.append)
        tr.play(False)
        tr._loop_box.setChecked(False)
        tr.set_speed(1.0)
        ph.loop_range = (0, ph.n_frames - 1)
    assert set(seen) <= set(range(40, 45))
    monkeypatch.setattr(QtWidgets.QInputDialog, "getInt", staticmethod(lambda *a, **k: (17, True)))
    qtbot.keyClick(win.grid.views[0], Qt.Key.Key_G, Qt.KeyboardModifier.ControlModifier)
    _settle(qtbot, win, 17)
    _check_all_on(win, 17)
