"""The review and annotation desk on the window exactly as ``pop3d-app`` builds it (``build_window``).

A 12-keypoint body plan (the pigeon plus three), synthesised with video, 2 birds:
layout sizes with both tool docks open at 1800x1000 and 1024x700, F2/F3 bring
their dock to the front, the layout kept in an isolated QSettings (a corrupt one
ignored), the flag strip after PgDown, verdict keys moving on to the next
unreviewed flag with the verdict lane's colours, template reasons for a refused
keypoint, and the keypoint past the ninth chosen with the cycle key.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from PySide6 import QtCore

from app_tools_fixtures import press_key

pytestmark = [pytest.mark.gui]

EXTRA = (("hd_crown", "hd", "#808000"), ("bp_leftWing", "bp", "#008080"), ("bp_rightWing", "bp", "#800080"))


def _plan():
    from pop3d.species import Keypoint, default_species

    sp = default_species()
    return dataclasses.replace(sp, keypoints=sp.keypoints + tuple(Keypoint(*k) for k in EXTRA))


@pytest.fixture(scope="module")
def settings(tmp_path_factory):
    """A QSettings file of its own: the tests never read or write the user's."""
    folder = tmp_path_factory.mktemp("settings")
    for fmt in (QtCore.QSettings.Format.NativeFormat, QtCore.QSettings.Format.IniFormat):
        QtCore.QSettings.setPath(fmt, QtCore.QSettings.Scope.UserScope, str(folder))
    return QtCore.QSettings(str(folder / "layout.ini"), QtCore.QSettings.Format.IniFormat)


@pytest.fixture(scope="module")
def desk(qapp, tmp_path_factory, settings, vtk_gl):  # noqa: F811
    """(window, tools) over a synthetic 12-keypoint sequence with flags, built by ``build_window``."""
    from app.__main__ import build_window
    from app.gl_check import configure_vtk
    from pop3d.io.dataset import resolve_sequence_dir
    from pop3d.state.session import Flags, Session
    from pop3d.synth import synthesize

    root = tmp_path_factory.mktemp("desk")
    synthesize(root / "data", birds=2, seconds=3, seed=4, resolution=(320, 180), species=_plan(), progress=False)
    seq = resolve_sequence_dir(root / "data")
    session = Session.open(seq, workspace=root / "ws", predictions=False)
    session.set_flags(Flags(np.array([5, 6, 30, 45]), np.array([0, 0, 1, 0]), np.array([1, 1, 0, -1]),
                            np.array(["fit_residual", "fit_residual", "gesd", "gesd"], object),
                            np.array([2.5, 1.5, 4.25, 3.0])))
    vtk_ok, reason = configure_vtk()
    win = build_window(session, (1800, 1000), 0, vtk_ok, reason, settings=settings)
    win.layout_settings = None  # the tests save explicitly
    yield win, win.tools
    win.close()
    qapp.processEvents()


def _wait(qtbot, win, frame=None):
    qtbot.waitUntil(lambda: win.is_settled() and (frame is None or win.session.playhead.frame == frame),
                    timeout=60000)


def _resize(qtbot, win, w, h):
    win.resize(w, h)
    qtbot.waitUntil(lambda: win.width() == w and win.height() == h, timeout=10000)
    for _ in range(5):
        qtbot.wait(50)  # the split follows the new size on the next event-loop turns
    _wait(qtbot, win)


def _front(dock) -> bool:
    return dock.isVisible() and not dock.visibleRegion().isEmpty()


def test_docks_take_room_from_the_3d_panel_and_f3_raises_review(desk, qtbot):
    win, tools = desk
    _resize(qtbot, win, 1800, 1000)
    qtbot.waitUntil(lambda: win.scene.paints_outside_qt, timeout=60000)  # the deferred 3D panel is built
    closed = [v.width() for v in win.grid.views]
    assert win.scene.isVisible()
    press_key(win, "F2")
    qtbot.waitUntil(lambda: _front(tools.annotation_dock), timeout=5000)
    press_key(win, "F3")  # Annotate is open: F3 brings Review to the front
    qtbot.waitUntil(lambda: _front(tools.review_dock), timeout=5000)
    assert tools.annotation_dock.toggleViewAction().isChecked() and not _front(tools.annotation_dock)
    _resize(qtbot, win, 1800, 1000)
    widths = [v.width() for v in win.grid.views]
    assert min(widths) >= 400, widths
    assert min(widths) >= min(closed) - 4  # the videos kept their room: the dock took the 3D panel's
    assert win.scene.isVisible() and win.scene.width() < 700
    _resize(qtbot, win, 1024, 700)
    assert win.width() == 1024
    widths = [v.width() for v in win.grid.views]
    assert min(widths) >= 230, widths
    assert not win.scene.isVisible()  # no room left for it: hidden, not squeezed
    press_key(win, "F2")  # Review in front: F2 brings Annotate back
    qtbot.waitUntil(lambda: _front(tools.annotation_dock), timeout=5000)
    _resize(qtbot, win, 1800, 1000)
    assert win.scene.isVisible()


def test_layout_restored_from_settings_and_a_corrupt_one_ignored(desk, qtbot, settings):
    from app.window_layout import restore_layout, save_layout

    win, tools = desk
    _resize(qtbot, win, 1800, 1000)
    tools.show_docks(True)
    win.set_scene_wanted(False)
    qtbot.waitUntil(lambda: not win.scene.isVisible(), timeout=5000)
    save_layout(win, settings)
    tools.show_docks(False)
    win.set_scene_wanted(True)
    qtbot.waitUntil(lambda: win.scene.isVisible(), timeout=5000)
    # the size stays (restoring it too would clamp to the Xvfb screen)
    assert restore_layout(win, QtCore.QSettings(settings.fileName(), QtCore.QSettings.Format.IniFormat),
                          geometry=False)
    qtbot.waitUntil(lambda: not win.scene.isVisible() and tools.annotation_dock.toggleViewAction().isChecked(),
                    timeout=5000)
    assert not win.scene_action.isChecked()

    tools.show_docks(False)
    win.set_scene_wanted(True)
    qtbot.waitUntil(lambda: win.scene.isVisible(), timeout=5000)
    def snapshot():
        return (tools.annotation_dock.toggleViewAction().isChecked(), tools.review_dock.toggleViewAction().isChecked(),
                win.panels.scene_wanted, win.panels.grid_fraction, win.size().toTuple(), win.scene.isVisible())

    before = snapshot()
    settings.setValue("layout/state", QtCore.QByteArray(b"\x00garbage, not a Qt layout"))
    settings.sync()
    assert not restore_layout(win, settings, geometry=False)  # ignored: the layout stays as it is
    assert snapshot() == before and win.panels.scene_wanted
    settings.setValue("layout/grid_fraction", "wide")
    assert not restore_layout(win, settings, geometry=False)
    with open(settings.fileName(), "wb") as fh:  # not even an INI file
        fh.write(bytes(range(256)) * 4)
    assert not restore_layout(win, QtCore.QSettings(settings.fileName(), QtCore.QSettings.Format.IniFormat),
                              geometry=False)
    assert snapshot() == before


def test_flag_strip_after_pgdown_selects_the_bird_and_says_why(desk, qtbot):
    win, _tools = desk
    s = win.session
    s.select_bird(None)
    s.playhead.frame = 10
    _wait(qtbot, win, 10)
    press_key(win, "PgDown")
    _wait(qtbot, win, 30)
    assert s.selected_bird == 1
    text = win.flag_strip.text
    bp = [k.name for k in s.species.keypoints if k.body == "bp"]
    for part in (f"bird {s.birds[1]}", "reason gesd (4.25)", "part bp", "keypoints " + ", ".join(bp),
                 "flag 3/4"):
        assert part in text, (part, text)
    assert "views Cam" in text, text
    assert f"bird {s.birds[1]}" in win._status.text() and "bird -" not in win._status.text()
    assert _tools.review_panel.key() == (30, s.birds[1], "bp")  # the review list (and its crops) follows
    press_key(win, "PgUp")
    _wait(qtbot, win, 6)
    assert s.selected_bird == 0 and "reason fit_residual" in win.flag_strip.text


def test_verdict_keys_move_to_the_next_unreviewed_flag_in_distinct_colours(desk, qtbot):
    from app.timeline_view import VERDICT_COLORS
    from pop3d.review.verdicts import SetVerdict

    win, tools = desk
    s, tl = win.session, win.timeline
    tools.show_docks(True)
    tools.doc.edits.push(SetVerdict(tools.doc.verdicts, 30, s.birds[1], "bp", "accept"))  # reviewed already
    win.transport.flags.go(0)  # frame 5, bird 0, head
    _wait(qtbot, win, 5)
    press_key(win, "R")
    _wait(qtbot, win, 6)
    assert tools.doc.verdicts.get(5, s.birds[0], "hd")[0] == "reject"
    assert "verdict none yet" in win.flag_strip.text
    press_key(win, "A")
    _wait(qtbot, win, 45)  # 30 has a verdict: skipped
    assert tools.doc.verdicts.get(6, s.birds[0], "hd")[0] == "accept"
    assert "reason gesd" in win.flag_strip.text and "part whole bird" in win.flag_strip.text
    tl.show_range(0, s.n_frames - 1)
    qtbot.wait(50)
    img, names = tl.grab().toImage(), tl.lanes.names

    def color(frame, lane):
        p = tl.mapFromScene(tl.getViewBox().mapViewToScene(QtCore.QPointF(frame, names.index(lane) + 0.5)))
        c = img.pixelColor(p)
        return c.red(), c.green(), c.blue()

    assert color(5, f"{s.birds[0]} verdicts") == VERDICT_COLORS[2]
    assert color(6, f"{s.birds[0]} verdicts") == VERDICT_COLORS[1]
    assert color(30, f"{s.birds[1]} verdicts") == VERDICT_COLORS[1]
    assert color(20, f"{s.birds[0]} verdicts") not in VERDICT_COLORS.values()


def test_template_reasons_and_next_steps_shown_for_a_refused_keypoint(desk, qtbot):
    from pop3d.annotation.store import AnnotationStore, SetPoints
    from pop3d.pipeline.steps import load_poses, open_context, step_template

    win, tools = desk
    s = win.session
    ctx = open_context(s.sequence.path, tools.root)
    store = AnnotationStore([c.name for c in s.cameras], s.birds, list(s.species.keypoint_names))
    frames = [f for f in range(10, s.n_frames, 12)][:4]
    entries = []
    for f in frames:  # bird 0: keypoints 0-2 in every view that sees them; keypoint 3 in one view of one frame
        for c in range(len(s.cameras)):
            for k in range(3):
                uv = s.sequence.points2d[c, f, 0, s.species.keypoint_point_index[k]]
                if np.isfinite(uv).all():
                    entries.append((c, f, 0, k, tuple(uv)))
    uv = s.sequence.points2d[0, frames[0], 0, s.species.keypoint_point_index[3]]
    entries.append((0, frames[0], 0, 3, tuple(uv)))
    SetPoints(store, entries).redo()
    summary = step_template(ctx, store=store, poses=load_poses(ctx))
    tools.controller.set_bird(0)
    tools._on_template(summary)
    t, panel = tools.annotation_panel.template_table, tools.annotation_panel
    from app.annotation_panel import TEMPLATE_COLUMNS

    col = {name: i for i, name in enumerate(TEMPLATE_COLUMNS)}
    rows = {t.item(r, 0).text(): r for r in range(t.rowCount())}
    refused = rows[s.species.keypoint_names[3]]
    assert t.item(refused, col["status"]).text() == "refused"
    assert "one view of one frame" in t.item(refused, col["reason"]).text()
    assert "second view" in t.item(refused, col["what next"]).text()
    placed = rows[s.species.keypoint_names[0]]
    assert t.item(placed, col["status"]).text() in ("good", "uncertain")
    assert float(t.item(placed, col["uncert. mm"]).text()) > 0
    n_kp = len(s.species.keypoint_names)
    assert f"of {n_kp} keypoints of 1 annotated bird " in panel.template_label.text()  # bird 1 not counted
    assert "done" not in tools.job_bar.label.text() and "placed" in tools.job_bar.label.text()
    head = t.horizontalHeader()  # no column clipped: each is as wide as its contents (the table scrolls)
    for c in range(t.columnCount()):
        assert head.sectionSize(c) >= head.sectionSizeHint(c) - 1


def test_keypoint_past_the_ninth_chosen_with_the_cycle_key(desk, qtbot):
    win, tools = desk
    ctrl, panel = tools.controller, tools.annotation_panel
    tools.show_docks(True)
    press_key(win, "9")
    assert ctrl.keypoint == 8
    press_key(win, "`")
    assert ctrl.keypoint == 9 and panel.kp_list.currentRow() == 9
    assert "hd_crown" in panel.kp_list.currentItem().text() or ctrl.species.keypoint_names[9] in \
        panel.kp_list.currentItem().text()
    press_key(win, "`")
    press_key(win, "`")
    assert ctrl.keypoint == 11
    press_key(win, "`")  # wraps
    assert ctrl.keypoint == 0
    press_key(win, "~")
    assert ctrl.keypoint == 11
    panel.kp_list.setCurrentRow(10)  # or the list
    assert ctrl.keypoint == 10
    assert any("`" in keys for _m, keys, _t in win.help_rows())


def test_help_lists_each_shortcut_once_and_fits_the_window(desk, qtbot):
    win, _tools = desk
    _resize(qtbot, win, 1024, 700)
    rows = win.help_rows()
    texts = [t for _m, _k, t in rows]
    assert texts.count("Play / pause") == 1 and texts.count("Next flagged frame") == 1
    win.show_help()
    box = win._help_box
    qtbot.waitUntil(box.isVisible, timeout=5000)
    assert box.height() <= win.height() and "PgDown" in box.text()
    box.close()
    _resize(qtbot, win, 1800, 1000)


def test_suggested_frames_are_listed_in_order(desk, qtbot):
    _win, tools = desk
    panel = tools.annotation_panel
    got = panel.suggest()
    assert got == sorted(got) and len(got) >= 2
    listed = [panel.frame_list.item(i).data(QtCore.Qt.ItemDataRole.UserRole) for i in range(panel.frame_list.count())
              if "suggested" in panel.frame_list.item(i).text()]
    assert listed == sorted(listed)


def test_a_finished_job_line_leaves_the_status_bar(desk, qtbot):
    from app.annotation_tools import JOB_MESSAGE_MS

    _win, tools = desk
    with qtbot.waitSignal(tools.runner.finished, timeout=20000):
        tools.runner.start("noop", lambda: 1)
    assert tools.job_bar.label.text() == "noop: done"
    timer = tools._job_label_timer
    assert timer.isActive() and timer.interval() == JOB_MESSAGE_MS
    timer.start(20)  # the same timer, sooner
    qtbot.waitUntil(lambda: tools.job_bar.label.text() == "", timeout=5000)
    timer.setInterval(JOB_MESSAGE_MS)


def test_layout_saved_on_close_is_the_next_windows(qapp, qtbot, tmp_path):
    """Two sessions in a row (without VTK, cheap): what the first left is how the second opens."""
    from app.__main__ import build_window
    from pop3d.synth.builder import walking_sequence
    from pop3d.state.session import Session

    store = QtCore.QSettings(str(tmp_path / "layout.ini"), QtCore.QSettings.Format.IniFormat)
    first = build_window(Session(walking_sequence()), (1400, 900), 0, False, "not needed", settings=store)
    assert not first.tools.review_dock.toggleViewAction().isChecked() and first.panels.scene_wanted
    first.tools.toggle_dock(first.tools.review_dock)
    first.set_scene_wanted(False)
    first.close()
    again = QtCore.QSettings(str(tmp_path / "layout.ini"), QtCore.QSettings.Format.IniFormat)
    second = build_window(Session(walking_sequence()), (1400, 900), 0, False, "not needed", settings=again)
    try:
        qtbot.waitUntil(lambda: second.tools.review_dock.isVisible(), timeout=5000)
        assert not second.panels.scene_wanted and not second.scene_action.isChecked()
    finally:
        second.close()


def test_timeline_redoes_the_counts_of_a_lane_changed_in_place(qapp):
    from app.timeline_view import TimelineView
    from pop3d.state.session import Lanes

    masks = np.zeros((3, 100), bool)
    masks[0, 10] = True
    tl = TimelineView()
    try:
        tl.set_lanes(Lanes(("a", "b", "c"), np.array([0, 0, 1]), ("flags", "gaps", "flags"), masks))
        assert tl._cumsum[:, -1].tolist() == [1, 0, 0]
        masks[1, 20:30] = True  # the same array, changed
        tl.set_lanes(Lanes(("a", "b", "c"), np.array([0, 0, 1]), ("flags", "gaps", "flags"), masks))
        assert tl._cumsum[:, -1].tolist() == [1, 10, 0] and tl._cumsum[1, 25] == 5
    finally:
        tl.close()


def test_a_job_line_is_never_drawn_over_a_status_message(desk, qtbot):
    """A temporary message and a running job: the job bar stays beside the message (QStatusBar's own
    hiding of its normal widgets was undone by the relayout when the progress bar appeared, and the
    two lines were drawn over each other)."""
    import threading

    win, tools = desk
    bar, job = win.statusBar(), tools.job_bar
    release = threading.Event()
    bar.showMessage("a temporary message", 60000)
    with qtbot.waitSignal(tools.runner.finished, timeout=20000):
        tools.runner.start("wait", lambda: release.wait(10))
        qtbot.waitUntil(lambda: job.bar.isVisible(), timeout=5000)
        qtbot.wait(50)  # the queued relayout that used to show the job bar under the message
        shown = bar.currentMessage()  # ours, or one the window showed since (detector predictions loaded)
        left = job.mapTo(bar, QtCore.QPoint(0, 0)).x()
        assert shown and job.isVisible() and left >= bar.fontMetrics().horizontalAdvance(shown)
        release.set()
    bar.clearMessage()
