"""The review panel like a user: filter flags, jump, verdicts saved / undoable / surviving reopen, fixes."""

import numpy as np
import pytest

from app.review_panel import VERDICT_COLUMN
from app_tools_fixtures import click_view, press_key, zoom_view
from pop3d.export.loading import read_verdicts as export_read_verdicts
from pop3d.review.document import EditDocument

pytestmark = pytest.mark.gui


def _row(panel, frame):
    for r in range(panel.table.rowCount()):
        if panel.key(r)[0] == frame:
            return r
    raise AssertionError(f"frame {frame} not listed")


def test_filters_list_the_flags(tools):
    rp = tools.review_panel
    rp.bird_filter.setCurrentIndex(0)
    rp.reason_filter.setCurrentIndex(0)
    assert [rp.key(r)[0] for r in range(rp.table.rowCount())] == [5, 6, 30, 45]
    rp.bird_filter.setCurrentIndex(2)  # second bird
    assert [rp.key(r)[:2] for r in range(rp.table.rowCount())] == [(30, tools.session.birds[1])]
    rp.bird_filter.setCurrentIndex(0)
    rp.reason_filter.setCurrentIndex(rp.reason_filter.findText("fit_residual"))
    assert [rp.key(r)[0] for r in range(rp.table.rowCount())] == [5, 6]
    rp.reason_filter.setCurrentIndex(0)


def test_verdict_is_saved_undoable_and_survives_reopen(qtbot, app_window, tools):
    win, rp, s = app_window, tools.review_panel, tools.session
    rp.select_row(_row(rp, 30))
    qtbot.waitUntil(lambda: win.grid.all_shown(30), timeout=20000)
    assert s.playhead.frame == 30 and s.selected_bird == 1
    press_key(win, "R")
    key = (30, s.birds[1], "bp")
    assert tools.doc.verdicts.get(*key) == ("reject", "")
    path = tools.doc.verdicts_path
    rej = export_read_verdicts(path, list(s.birds), s.species, s.n_frames)
    body = np.asarray(s.species.keypoint_body) == 0
    assert rej[30, 1, body].all() and rej.sum() == body.sum()  # export leaves these keypoints out
    assert rp.table.item(_row(rp, 30), VERDICT_COLUMN).text() == "reject"
    assert s.verdicts[30, 1]  # timeline lane
    press_key(win, "Ctrl+Z")
    assert tools.doc.verdicts.get(*key) is None and "30," not in path.read_text()
    assert rp.table.item(_row(rp, 30), VERDICT_COLUMN).text() == ""
    press_key(win, "Ctrl+Shift+Z")
    assert tools.doc.verdicts.get(*key) == ("reject", "")
    reopened = EditDocument.open(tools.root, s.sequence.name, [c.name for c in s.cameras], s.birds, s.species)
    assert reopened.verdicts.get(*key) == ("reject", "")
    reopened.close()


def test_fix_from_clicks_replaces_the_propagated_keypoints(qtbot, app_window, tools):
    win, rp, s, ctrl = app_window, tools.review_panel, tools.session, tools.controller
    rp.select_row(_row(rp, 45))  # bird 0, whole bird
    qtbot.waitUntil(lambda: win.grid.all_shown(45), timeout=20000)
    assert not rp.give_verdict("fix")  # no clicks yet: nothing to fix from
    k = list(s.species.keypoint_names).index("hd_nose")
    p = s.species.keypoint_point_index[k]
    before2 = s.points2d[:, 45, 0, p].copy()
    moved = s.sequence.points3d[45, 0, p] + [30.0, 0.0, 0.0]  # the "right" nose, 30 mm off
    ctrl.set_keypoint(k)
    for c in (1, 3):
        uv = s.cameras[c].project(moved[None])[0]
        zoom_view(win.grid.views[c], uv, 24.0)
        click_view(ctrl, c, uv)
        win.grid.views[c].reset_zoom()
    press_key(win, "X")  # the verdict, then on to the next unreviewed flag
    assert s.playhead.frame != 45 and tools.flag_review.verdict_of(win.transport.flags.current()) is None
    s.playhead.frame = 45
    qtbot.waitUntil(lambda: win.grid.all_shown(45), timeout=20000)
    fixed = tools.doc.fixes.get(45, s.birds[0], "hd_nose")
    assert fixed is not None and np.linalg.norm(fixed - moved) < 10
    assert tools.doc.verdicts.get(45, s.birds[0], "")[0] == "fix"
    for c in (0, 2):  # the other views now show the fixed keypoint
        assert np.hypot(*(s.points2d[c, 45, 0, p] - s.cameras[c].project(fixed[None])[0])) < 1e-6
        drawn = win.grid.views[c].overlay_points("keypoints") - 0.5
        assert (np.hypot(*(drawn - s.points2d[c, 45, 0, p]).T) < 1e-6).any()
    assert tools.doc.fixes_path.read_text().count("hd_nose") == 1
    ctrl.undo()  # fix + verdict are one step
    assert tools.doc.fixes.get(45, s.birds[0], "hd_nose") is None
    assert tools.doc.verdicts.get(45, s.birds[0], "") is None
    assert np.allclose(s.points2d[:, 45, 0, p], before2, equal_nan=True)
    ctrl.undo()
    ctrl.undo()  # the two clicks
    assert tools.doc.annotations.get(1, 45, 0, k) is None
