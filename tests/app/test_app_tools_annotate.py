"""Drive the real window like a user: click to annotate, undo/redo, live triangulation in every view and in 3D."""

import numpy as np
import pytest
from PySide6 import QtCore

from app_tools_fixtures import click_view, press_key, zoom_view
from app.colors import keypoint_colors

pytestmark = pytest.mark.gui


def _go(qtbot, win, frame):
    win.session.playhead.frame = frame
    qtbot.waitUntil(lambda: win.grid.all_shown(frame), timeout=20000)


@pytest.mark.parametrize("zoom_width", [None, 40.0, 9.0])
def test_click_adds_annotation_where_clicked_and_undo_redo(qtbot, app_window, tools, zoom_width):
    win, ctrl, store = app_window, tools.controller, tools.doc.annotations
    frame = {None: 3, 40.0: 4, 9.0: 7}[zoom_width]
    _go(qtbot, win, frame)
    ctrl.set_bird(0)
    press_key(win, "3")  # keypoint 3 by keyboard
    assert ctrl.keypoint == 2
    view = win.grid.views[1]
    target = np.array([171.3, 88.6])
    if zoom_width is None:
        view.reset_zoom()
    else:
        zoom_view(view, target, zoom_width)
    pt = click_view(ctrl, 1, target)
    # where the mouse really was, in image px (OpenCV convention), by the view's own mapping
    sp = view.vb.mapSceneToView(view.mapToScene(pt))
    expected = (sp.x() - 0.5, sp.y() - 0.5)
    got = store.get(1, frame, 0, 2)
    assert got is not None and np.allclose(got, expected, atol=1e-6)
    (x0, x1), (y0, y1) = view.vb.viewRange()  # what the view shows, whatever the window's layout made of it
    tol = 0.75 * max((x1 - x0) / view.vb.width(), (y1 - y0) / view.vb.height())  # a widget pixel, in image px
    assert np.hypot(*(np.asarray(got) - target)) <= tol
    # the click is drawn where it was made
    drawn = np.stack(ctrl._overlays[1].clicks.getData(), -1) - 0.5  # scene px -> OpenCV px
    assert np.isclose(drawn, got, atol=1e-9).all(-1).any()
    press_key(win, "Ctrl+Z")
    assert store.get(1, frame, 0, 2) is None
    press_key(win, "Ctrl+Shift+Z")
    assert store.get(1, frame, 0, 2) == got
    view.reset_zoom()


def test_drag_moves_a_click_as_one_undo_step(qtbot, app_window, tools):
    from PySide6.QtTest import QTest

    win, ctrl, store, h = app_window, tools.controller, tools.doc.annotations, tools.doc.history
    _go(qtbot, win, 9)
    ctrl.set_bird(0)
    ctrl.set_keypoint(0)
    view = win.grid.views[0]
    view.reset_zoom()
    start = np.array([100.0, 60.0])
    click_view(ctrl, 0, start)
    first = store.get(0, 9, 0, 0)
    n = len(h)
    a = ctrl.px_to_widget(0, first)
    a = QtCore.QPoint(round(a.x()), round(a.y()))
    b = a + QtCore.QPoint(30, 12)
    QTest.mousePress(view.viewport(), QtCore.Qt.MouseButton.LeftButton, QtCore.Qt.KeyboardModifier.NoModifier, a)
    for i in range(1, 7):
        QTest.mouseMove(view.viewport(), a + (b - a) * (i / 6))
    QTest.mouseRelease(view.viewport(), QtCore.Qt.MouseButton.LeftButton, QtCore.Qt.KeyboardModifier.NoModifier, b)
    moved = store.get(0, 9, 0, 0)
    assert len(h) == n + 1  # one command for the whole drag
    assert np.hypot(*(np.asarray(moved) - first)) > 10
    sp = view.vb.mapSceneToView(view.mapToScene(b))
    assert np.allclose(moved, (sp.x() - 0.5, sp.y() - 0.5), atol=1e-6)
    ctrl.undo()
    assert store.get(0, 9, 0, 0) == first
    ctrl.undo()
    assert store.get(0, 9, 0, 0) is None


def test_two_views_give_3d_point_and_reprojections_within_a_pixel(qtbot, app_window, tools):
    win, ctrl, store = app_window, tools.controller, tools.doc.annotations
    s = win.session
    frame, bird = 20, 1  # (bird 1's head is missing on frames 10-14)
    _go(qtbot, win, frame)
    ctrl.set_bird(bird)
    k = list(s.species.keypoint_names).index("hd_beak")
    ctrl.set_keypoint(k)
    p = s.species.keypoint_point_index[k]
    truth3 = s.sequence.points3d[frame, bird, p]
    truth2 = np.stack([cam.project(truth3[None])[0] for cam in s.cameras])
    for c in (0, 2):
        zoom_view(win.grid.views[c], truth2[c], 24.0)  # as a user zooms in to click precisely
        click_view(ctrl, c, truth2[c])
        win.grid.views[c].reset_zoom()
    live = ctrl.live
    assert np.linalg.norm(live.points[bird, k] - truth3) < 15.0  # mm, from two ~0.1 px clicks
    for c in (1, 3):  # reprojections in the views that were not clicked
        assert np.hypot(*(live.reprojected[c, bird, k] - truth2[c])) < 1.0
        drawn = np.stack(ctrl._overlays[c].reproj.getData(), -1) - 0.5
        assert (np.hypot(*(drawn - truth2[c]).T) < 1.0).any()
    # residual shown in the clicked views is small; the 3D panel holds the point in its keypoint colour
    assert (live.residual[[0, 2], bird, k] < 0.5).all()
    pts, cols = ctrl.live_points_3d()
    drawn_rgb = keypoint_colors([kp.rgb for kp in s.species.keypoints])[k]  # the plan colour, off identity colours
    assert np.allclose(pts, live.points[bird, k][None]) and tuple(cols[0]) == drawn_rgb
    assert np.allclose(win.scene.live_points, pts)  # given to the 3D panel (or its placeholder)
    if win.scene.paints_outside_qt:
        win.scene.render_now()
        img = win.scene.grab_image()
        u, v = np.round(win.scene.world_to_pixel(pts)[0]).astype(int)
        patch = img[max(v - 2, 0):v + 3, max(u - 2, 0):u + 3].reshape(-1, 3).astype(int)
        assert (np.abs(patch - np.array(drawn_rgb)).sum(-1) < 40).any()
    for _ in (0, 2):  # one undo per clicked view
        ctrl.undo()
    assert store.get(0, frame, bird, k) is None


def test_switching_workspace_shows_its_edits(qtbot, app_window, tools, tmp_path):
    from pop3d.annotation.store import SetPoint
    from pop3d.review.document import EditDocument

    s, ctrl = app_window.session, tools.controller
    other = EditDocument.open(tmp_path, s.sequence.name, [c.name for c in s.cameras], s.birds, s.species)
    other.edits.push(SetPoint(other.annotations, 2, 33, 1, "bp_tail", (55.5, 66.25)))
    other.close()  # not saved: it comes from the journal
    first = tools.root
    _go(qtbot, app_window, 33)
    assert app_window.add_tools(workspace=tmp_path) is tools and tools.root == tmp_path
    k = list(s.species.keypoint_names).index("bp_tail")
    assert np.allclose(ctrl.live.clicks[2, 1, k], (55.5, 66.25)) and s.annotated[33, 1]
    drawn = np.stack(ctrl._overlays[2].clicks.getData(), -1) - 0.5
    assert np.isclose(drawn, (55.5, 66.25)).all(-1).any()
    app_window.add_tools(workspace=first)
    assert tools.root == first and np.isnan(ctrl.live.clicks[2, 1, k]).all() and not s.annotated[33, 1]


def test_not_visible_and_delete_keys_act_on_the_last_view(qtbot, app_window, tools):
    win, ctrl, store = app_window, tools.controller, tools.doc.annotations
    _go(qtbot, win, 40)
    ctrl.set_bird(1)
    press_key(win, "5")
    win.grid.views[3].reset_zoom()
    click_view(ctrl, 3, (150.0, 90.0))
    assert ctrl.active_camera == 3 and store.get(3, 40, 1, 4) is not None
    press_key(win, "N")
    assert store.get(3, 40, 1, 4) == "not_visible"
    assert "not visible in 1" in tools.annotation_panel.kp_list.item(4).text()
    press_key(win, "Del")
    assert store.get(3, 40, 1, 4) is None
    for _ in range(3):
        press_key(win, "Ctrl+Z")
    assert store.get(3, 40, 1, 4) is None and not tools.session.annotated[40, 1]
