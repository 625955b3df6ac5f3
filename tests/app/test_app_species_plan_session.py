"""A new species end to end in the GUI: a 12-keypoint plan built in the species editor, synthesised,
opened in the shipped window with its colours and skeleton, and a keypoint past the ninth annotated."""

import numpy as np
import pytest
from PySide6 import QtCore

from app_tools_fixtures import click_view

pytestmark = [pytest.mark.gui]

HEAD = ["beak", "crown", "leftEye", "rightEye", "throat"]
BODY = ["leftShoulder", "rightShoulder", "leftWing", "rightWing", "tail", "belly", "back"]


def _build_plan(ed):
    ed.name_edit.setText("finch")
    ed.add_body("head", "hd", ["hd1", "hd2"])  # one marker short: the dialog says so
    for n in HEAD:
        ed.add_keypoint(f"hd_{n}", "hd")
    ed.add_body("backpack", "bp", ["bp1", "bp2", "bp3", "bp4"])
    for n in BODY:
        ed.add_keypoint(f"bp_{n}", "bp")
    for a, b in [("hd_beak", "hd_crown"), ("hd_leftEye", "hd_rightEye"), ("hd_throat", "bp_back"),
                 ("bp_leftShoulder", "bp_rightShoulder"), ("bp_leftWing", "bp_tail"), ("bp_rightWing", "bp_tail")]:
        ed.add_edge(a, b)
    for side in ("Eye", "Shoulder", "Wing"):
        prefix = "hd" if side == "Eye" else "bp"
        ed.add_pair(f"{prefix}_left{side}", f"{prefix}_right{side}")


def test_editor_lists_every_problem_in_the_dialog(qtbot):
    from app.species_editor import SpeciesEditor

    ed = SpeciesEditor()
    qtbot.addWidget(ed)
    assert not ed.check() and "at least one body" in ed.message.text()
    _build_plan(ed)
    ed.add_keypoint("wing_tip", "wg", "#12345")  # unknown body, bad colour
    ed.add_edge("hd_beak", "hd_nose")  # no such point
    found = ed.problems()
    assert any("2 markers" in p and "at least 3" in p for p in found), found
    assert any("'wg'" in p for p in found) and any("'#12345'" in p for p in found)
    assert any("hd_nose" in p for p in found)
    assert not ed.check() and "problem(s)" in ed.message.text()
    assert ed.save("/nonexistent/never.toml") is None  # refused, no exception
    for _ in range(31 - ed.keypoints.rowCount()):
        ed.add_keypoint(f"bp_extra{ed.keypoints.rowCount()}", "bp")
    assert any("at most 30" in p for p in ed.problems())


def test_new_plan_opens_with_its_colours_and_skeleton_and_keypoint_11_is_annotated(
        qtbot, tmp_path, vtk_gl):  # noqa: F811
    from app import overlay_legend
    from app.__main__ import build_window
    from app.colors import IDENTITY, MIN_DELTA_E, keypoint_colors
    from app.gl_check import configure_vtk
    from app.species_editor import SpeciesEditor
    from pop3d.color_difference import delta_e2000
    from pop3d.io.dataset import resolve_sequence_dir
    from pop3d.species import read_species
    from pop3d.state.session import Session
    from pop3d.synth import synthesize

    ed = SpeciesEditor()
    qtbot.addWidget(ed)
    _build_plan(ed)
    ed.bodies.item(0, 2).setText("hd1, hd2, hd3")  # the minimum for a rigid body
    assert ed.check(), ed.message.text()
    colours = [ed.keypoints.item(r, 2).text() for r in range(ed.keypoints.rowCount())]
    assert len(set(colours)) == 12  # suggested colours differ
    rgb = np.array([[int(c[i:i + 2], 16) for i in (1, 3, 5)] for c in colours], float)
    assert delta_e2000(rgb[:, None], np.array(IDENTITY, float)[None]).min() >= MIN_DELTA_E
    plan = ed.save(tmp_path / "finch.toml")
    sp = read_species(plan)
    assert len(sp.keypoints) == 12 and sp.keypoint_names[10] == "bp_belly" and len(sp.bodies[0].markers) == 3

    synthesize(tmp_path / "data", birds=2, seconds=2, seed=5, resolution=(960, 540), video=False,
               species=plan, progress=False)
    session = Session.open(resolve_sequence_dir(tmp_path / "data"), predictions=False)
    assert session.species.keypoint_names == sp.keypoint_names
    ok, reason = configure_vtk()
    win = build_window(session, (1500, 900), 10, ok, reason)
    try:
        qtbot.waitUntil(lambda: win.scene.paints_outside_qt and win.is_settled(), timeout=60000)
        overlay_legend.install(win, show=True)
        # the legend and the views follow the plan: its keypoints, colours and skeleton
        assert [n for n, _ in win.legend.keypoint_entries()] == list(sp.keypoint_names)
        drawn = keypoint_colors([k.rgb for k in sp.keypoints])
        assert [c for _, c in win.legend.keypoint_entries()] == drawn
        view = win.grid.views[0]
        fills = {b.color().getRgb()[:3] for b in view.overlays.scatter["keypoints"].data["brush"]}
        assert fills <= set(drawn) and len(fills) > 9
        seg = view.overlays.birds[0].skeleton.getData()[0]
        f = session.playhead.frame
        edges = sp.skeleton_index
        ends = session.points2d[0, f, 0][edges]
        assert len(seg) == 2 * np.isfinite(ends).all(axis=(1, 2)).sum() > 0
        # annotate keypoint 11 (index 10, past the keys 1-9) from the Annotate dock's list, with a real click
        win.tools.show_docks(True)
        win.tools.annotation_panel.kp_list.setCurrentRow(10)
        ctrl = win.tools.controller
        assert ctrl.keypoint == 10
        session.select_bird(0)
        k_pt = sp.keypoint_point_index[10]
        truth = session.points2d[0, f, 0, k_pt]
        assert np.isfinite(truth).all()
        view.show_region(truth, 120)
        QtCore.QCoreApplication.processEvents()
        click_view(ctrl, 0, truth)
        got = ctrl.doc.annotations.get(0, f, 0, 10)
        assert got is not None and np.hypot(*(np.asarray(got) - truth)) < 1.0, got
        assert ctrl.doc.annotations.get(0, f, 0, 9) is None
        ctrl.place(1, session.points2d[1, f, 0, k_pt])  # a second view: a live 3D point for keypoint 11
        assert np.linalg.norm(ctrl.live.points[0, 10] - session.points3d[f, 0, k_pt]) < 20.0
    finally:
        win.close()
        QtCore.QCoreApplication.processEvents()
