"""Overlay layers, legend, ID labels and the 3D panel's view, on the window exactly as ``pop3d-app`` builds it.

One window (module scope: one VTK render window) over a small synthetic sequence
(3 birds, 960x540, no video), with the legend installed as the app installs it.
"""

import numpy as np
import pytest
from PySide6 import QtCore

from app_tools_fixtures import press_key

pytestmark = [pytest.mark.gui]


@pytest.fixture(scope="module")
def win(qapp, tmp_path_factory, vtk_gl):  # noqa: F811
    from app import overlay_legend
    from app.__main__ import build_window
    from app.gl_check import configure_vtk
    from pop3d.io.dataset import resolve_sequence_dir
    from pop3d.state.session import Session
    from pop3d.synth import synthesize

    root = tmp_path_factory.mktemp("overlays")
    synthesize(root / "data", birds=3, seconds=3, seed=4, resolution=(960, 540), video=False, progress=False)
    session = Session.open(resolve_sequence_dir(root / "data"), predictions=False)
    ok, reason = configure_vtk()
    w = build_window(session, (1800, 1000), 30, ok, reason)
    deadline = QtCore.QDeadlineTimer(60000)
    while not (w.scene.paints_outside_qt and w.is_settled()) and not deadline.hasExpired():
        qapp.processEvents()
    assert w.scene.paints_outside_qt and w.is_settled()
    assert not w.legend_dock.isVisible()  # the app installs the legend hidden (Ctrl+L shows it)
    assert overlay_legend.install(w, show=True) is w.legend_dock
    qapp.processEvents()
    yield w
    w.close()
    qapp.processEvents()


def _predictions(session):
    """Detector-like predictions: the keypoints' 2D positions, 2 px off."""
    kp = session.points2d[..., session.species.keypoint_point_index, :]
    return kp + 2.0


def _n(data) -> int:
    """Points in a pyqtgraph item's getData() x array (None when empty)."""
    return 0 if data[0] is None else len(data[0])


def _scene_actor(scene, name):
    return scene.actors.actor[name]


def _layer_items(win, name):
    """Number of items each video view now draws for layer ``name``."""
    ctrl = win.tools.controller
    out = []
    for c, v in enumerate(win.grid.views):
        if name in ("keypoints", "markers", "predictions"):
            out.append(len(v.overlay_points(name)))
        elif name == "skeleton":
            out.append(sum(_n(it.skeleton.getData()) for it in v.overlays.birds))
        elif name == "boxes":
            out.append(sum(_n(it.box.getData()) for it in v.overlays.birds))
        elif name == "ids":
            out.append(len(v.id_label_rects()))
        elif name == "clicks":
            out.append(_n(ctrl._overlays[c].clicks.getData()))
        else:  # reprojections, with their residual lines
            ov = ctrl._overlays[c]
            out.append(_n(ov.reproj.getData()) + _n(ov.residual.getData()))
    return out


def test_legend_lists_every_layer_and_the_plans_keypoints(win):
    from app.colors import keypoint_colors
    from pop3d.state.layers import LAYERS

    legend = win.legend
    sp = win.session.species
    assert list(legend.checks) == list(LAYERS)
    assert all(box.isChecked() and not box.icon().isNull() for box in legend.checks.values())
    names = [n for n, _ in legend.keypoint_entries()]
    assert names == list(sp.keypoint_names)
    assert [rgb for _, rgb in legend.keypoint_entries()] == keypoint_colors([k.rgb for k in sp.keypoints])
    assert [legend.bird_list.item(i).text() for i in range(legend.bird_list.count())] == list(win.session.birds)
    # Ctrl+L in the View menu shows / hides it
    act = next(a for a in win.findChildren(QtCore.QObject) if getattr(a, "text", None)
               and callable(a.text) and a.text() == "Show &legend")
    assert act.shortcut().toString() == "Ctrl+L" and win.legend_dock.isVisible()
    press_key(win, "Ctrl+L")
    assert not win.legend_dock.isVisible()
    press_key(win, "Ctrl+L")
    assert win.legend_dock.isVisible()


def test_each_toggle_hides_its_layer_in_all_four_views(win, qtbot):
    from pop3d.state.layers import LAYERS

    s, ctrl = win.session, win.tools.controller
    s.set_predictions(_predictions(s))
    s.select_bird(0)
    frame = s.playhead.frame
    truth = s.points2d[:, frame, 0, s.species.keypoint_point_index[0]]  # (C, 2)
    ctrl.set_keypoint(0)
    for c in range(4):  # a click in every view, each reprojected
        ctrl.place(c, truth[c] + 0.7)
    try:
        for name in LAYERS:
            before = _layer_items(win, name)
            assert len(before) == 4 and min(before) > 0, (name, before)
            win.legend.checks[name].click()
            assert not win.grid.views[0].layers.visible(name)
            if name in ("keypoints", "markers", "skeleton", "clicks"):  # the 3D panel follows these
                assert not _scene_actor(win.scene, name).GetVisibility(), name
            assert _layer_items(win, name) == [0, 0, 0, 0], name
            assert all(n == name or min(_layer_items(win, n)) > 0 for n in ("keypoints", "boxes")), name
            win.legend.checks[name].click()
            assert _layer_items(win, name) == before, name
            if name in ("keypoints", "markers", "skeleton", "clicks"):
                assert _scene_actor(win.scene, name).GetVisibility(), name
        # the View menu follows a legend toggle, and the legend follows the View menu
        view_act = next(a for a in win._view_actions if a.text() == "Show keypoints")
        win.legend.checks["keypoints"].click()
        assert not view_act.isChecked()
        view_act.setChecked(True)
        assert win.legend.checks["keypoints"].isChecked() and min(_layer_items(win, "keypoints")) > 0
    finally:
        for _ in range(4):
            ctrl.undo()


def test_keypoints_drawn_far_from_every_identity_colour(win):
    from app.colors import IDENTITY, MIN_DELTA_E
    from pop3d.color_difference import delta_e2000

    for v in win.grid.views:
        data = v.overlays.scatter["keypoints"].data
        assert len(data)
        fills = np.array([b.color().getRgb()[:3] for b in data["brush"]], float)
        rims = {tuple(p.color().getRgb()[:3]) for p in data["pen"]}
        assert rims <= set(IDENTITY)  # identity is the outline
        assert delta_e2000(fills[:, None], np.array(IDENTITY, float)[None]).min() >= MIN_DELTA_E
        assert v.overlays.pens[0].widthF() <= 1.0 and v.overlays.id_pen["keypoints"][0].widthF() <= 1.5  # thin at 1x


def _painted_boxes(view, frame):
    """Widget rectangles (x, y, w, h) of the boxes of ``frame``, mapped like a click (px_to_widget)."""
    out = {}
    for b in range(len(view.session.birds)):
        box = view.session.bbox[view.camera, frame, b]
        if np.isfinite(box).all():
            a, c = view.px_to_widget(box[:2]), view.px_to_widget(box[:2] + box[2:])
            out[b] = np.array([a.x(), a.y(), c.x() - a.x(), c.y() - a.y()])
    return out


def _painted_labels(view):
    """Widget rectangles (x, y, w, h) where the shown ID labels are painted (from the graphics scene)."""
    view.grab()  # paint: the view's transform is the one on screen
    out = {}
    for b, it in enumerate(view.overlays.birds):
        if it.label.isVisible():
            r = it.label.deviceTransform(view.viewportTransform()).mapRect(it.label.rect())
            out[b] = np.array([r.x(), r.y(), r.width(), r.height()], float)
    return out


def test_id_labels_cross_no_label_and_no_box_line(win, qtbot):
    from pop3d.labels_layout import crosses_outline, rects_overlap

    checked = 0
    s = win.session
    for frame in (0, 15, 30, 45, 60, 75):
        s.playhead.frame = frame
        qtbot.waitUntil(lambda: all(v.shown_frame == frame for v in win.grid.views), timeout=10000)
        for zoom in (False, True):
            for v in win.grid.views:
                if zoom:  # zoomed on a bird: labels move with the view, not with the image
                    box = s.bbox[v.camera, frame, 0]
                    v.show_region(box[:2] + box[2:] / 2, 3 * box[2])
                QtCore.QCoreApplication.processEvents()
                labels = _painted_labels(v)
                assert set(labels) == set(v.id_label_rects())
                boxes = _painted_boxes(v, frame)
                seen = {b for b, r in boxes.items() if r[0] < v.width() and r[1] < v.height()
                        and r[0] + r[2] > 0 and r[1] + r[3] > 0}
                assert set(labels) == seen  # every bird whose box is in sight has its name, no other
                for b, lab in labels.items():
                    assert not any(crosses_outline(lab, box) for box in boxes.values()), (frame, v.camera, b, zoom)
                    assert not any(rects_overlap(lab, o) for c, o in labels.items() if c != b), (frame, v.camera, b)
                    checked += 1
                v.reset_zoom()
    assert checked >= 6 * 4 * 2 * 2


def test_3d_panel_opens_fitted_to_every_camera_with_birds_large_enough(win):
    scene, s = win.scene, win.session
    scene.fit_view()
    scene.render_now()
    w, h = scene.render_window.GetSize()
    cams = np.array([c.center for c in s.cameras])
    for pts in (cams, scene._fit_points, scene._label_points):
        px = scene.world_to_pixel(pts)
        assert ((px >= 0) & (px <= [w - 1, h - 1])).all(), px
    f = s.playhead.frame
    heights = []
    for b in range(len(s.birds)):
        p = s.points3d[f, b]
        p = p[np.isfinite(p).all(1)]
        if len(p) >= 6:
            heights.append(np.ptp(scene.world_to_pixel(p)[:, 1]))
    # fitted to the whole rig, birds scale with the panel's short side: ~12 px in a 420x660 panel, was ~7 before
    assert heights and np.median(heights) >= 0.025 * min(w, h), (heights, w, h)
    img = scene.grab_image()
    assert img.mean() > 5


def test_focus_on_the_selected_bird_moves_the_focal_point_to_it(win, qtbot):
    scene, s = win.scene, win.session
    s.select_bird(1)
    f = s.playhead.frame
    pts = s.points3d[f, 1]
    pts = pts[np.isfinite(pts).all(1)]
    before = scene.world_to_pixel(pts)
    view_menu = next(a.menu() for a in win.menuBar().actions() if a.text().replace("&", "") == "View")
    assert scene.focus_action in view_menu.actions()  # listed in the View menu (and so in the help)
    press_key(win, "C")
    cam = scene.renderer.GetActiveCamera()
    assert np.allclose(cam.GetFocalPoint(), pts.mean(0), atol=1e-6)
    after = scene.world_to_pixel(pts)
    w, h = scene.render_window.GetSize()
    assert np.ptp(after[:, 1]) > 3 * np.ptp(before[:, 1]) and np.ptp(after, axis=0).max() > 0.2 * h
    assert np.allclose(after.mean(0), [w / 2, h / 2], atol=0.1 * h)
    s.select_bird(None)
    assert not scene.focus_selected()  # nothing selected: the view stays
    scene.fit_view()


def test_hovering_a_keypoint_names_it(win):
    scene, s = win.scene, win.session
    scene.fit_view()
    scene.render_now()
    f = s.playhead.frame
    b = 0
    k = s.species.keypoint_point_index[0]
    s.select_bird(b)
    assert scene.focus_selected()
    u, v = scene.world_to_pixel(s.points3d[f, b, k][None])[0]
    h = scene.render_window.GetSize()[1]
    text = scene.hover(int(round(u)), int(round(h - 1 - v)))
    assert text is not None and text.startswith(s.birds[b] + "  ")
    name = text.split("  ", 1)[1]
    p = s.species.point_index(name)
    uv = scene.world_to_pixel(s.points3d[f, b, p][None])[0]
    assert np.hypot(*(uv - [u, v])) < 10  # the point named is the one under the mouse
    assert scene.hover_text.GetVisibility() and scene.hover_text.GetInput() == text
    assert scene.hover(2, 2) is None and not scene.hover_text.GetVisibility()
    s.select_bird(None)
    scene.fit_view()
