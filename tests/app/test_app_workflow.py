"""A biologist's session in the window exactly as ``pop3d-app`` builds it (deferred 3D panel, tools hidden).

open -> annotation mode off: a click only pans -> F2 -> Tab selects a bird, the clicks annotate it ->
a keypoint clicked in two views -> its live 3D point is in the 3D panel at the triangulated position ->
template -> propagate -> QA -> a verdict -> export -> close; ``pop3d annotate-sim`` changes the clicks on
disk -> reopen shows them -> an edit -> kill -9 -> reopen restores the edit and keeps the command line's clicks.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PySide6 import QtCore

from app_tools_fixtures import click_view, press_key, zoom_view

pytestmark = [pytest.mark.gui, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def settings_dir(tmp_path, monkeypatch):
    """QSettings (and the XDG folders) in a temporary folder: the test never reads or writes the user's."""
    folder = tmp_path / "settings"
    folder.mkdir()
    for fmt in (QtCore.QSettings.Format.NativeFormat, QtCore.QSettings.Format.IniFormat):
        QtCore.QSettings.setPath(fmt, QtCore.QSettings.Scope.UserScope, str(folder))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(folder))
    return folder


@pytest.fixture
def sequence(tmp_path):
    """A small synthetic sequence (2 birds, 4 s, 960x540, no video) with simulated clicks on 8 frames."""
    from pop3d.cli import main as cli
    from pop3d.io.dataset import resolve_sequence_dir
    from pop3d.synth import synthesize

    synthesize(tmp_path / "data", birds=2, seconds=4, seed=3, resolution=(960, 540), video=False,
               faults=0.1, progress=False)
    seq = resolve_sequence_dir(tmp_path / "data")
    assert cli(["annotate-sim", str(seq), "--frames", "8", "--noise-px", "0.3", "--seed", "1"]) == 0
    return seq


def _open(seq, qtbot):
    from app.__main__ import build_window
    from app.gl_check import configure_vtk
    from pop3d.state.session import Session

    vtk_ok, reason = configure_vtk()
    win = build_window(Session.open(seq, predictions=False), (1400, 850), 0, vtk_ok, reason)
    qtbot.waitUntil(lambda: win.scene.paints_outside_qt, timeout=60000)  # the deferred 3D panel is built
    qtbot.waitUntil(win.is_settled, timeout=60000)
    return win


def _visible_target(session, frame):
    """(bird, keypoint, 3D point mm, {camera: px}) of a keypoint seen inside two cameras' images."""
    sp = session.species
    for b in range(len(session.birds)):
        for k, p in enumerate(sp.keypoint_point_index):
            x = session.points3d[frame, b, p]
            if not np.isfinite(x).all():
                continue
            px = {}
            for c, cam in enumerate(session.cameras):
                uv = cam.project(x[None])[0]
                if np.isfinite(uv).all() and (20 < uv).all() and uv[0] < cam.size[0] - 20 and uv[1] < cam.size[1] - 20:
                    px[c] = uv
            if len(px) >= 2:
                return b, k, x, dict(list(px.items())[:2])
    raise AssertionError("no keypoint seen by two cameras")


def test_workflow_click_live_3d_template_propagate_verdict_export_then_cli_edit_and_kill(
        qtbot, qapp, sequence, settings_dir, vtk_gl, tmp_path):
    from app.state_dump import window_state

    win = _open(sequence, qtbot)
    s, tools = win.session, win.tools
    ctrl, store = tools.controller, tools.doc.annotations
    state = window_state(win)
    sim_frames = state["annotated_frames"][s.birds[0]]
    assert len(sim_frames) == 8 and s.annotated[sim_frames, 0].all()  # lanes filled on open
    frame = next(f for f in range(5, s.n_frames) if f not in sim_frames)
    s.playhead.frame = frame
    qtbot.waitUntil(lambda: win.is_settled() and s.playhead.frame == frame, timeout=30000)
    bird, k, x3, px = _visible_target(s, frame)
    cams = list(px)

    # annotation mode is off while the tools are hidden: a click pans/does nothing
    zoom_view(win.grid.views[cams[0]], px[cams[0]], 24.0)
    click_view(ctrl, cams[0], px[cams[0]])
    assert store.get(cams[0], frame, bird, k) is None and not ctrl.enabled
    press_key(win, "F2")  # the Annotate panel: annotation mode
    assert ctrl.enabled and tools.annotation_dock.isVisible()

    # one selected bird: Tab selects, the clicks annotate that bird
    s.select_bird(None)
    for _ in range(bird + 1):
        press_key(win, "Tab")
    assert s.selected_bird == bird and ctrl.bird == bird
    ctrl.set_keypoint(k)
    for c in cams:
        zoom_view(win.grid.views[c], px[c], 24.0)  # as a user zooms in to click precisely
        click_view(ctrl, c, px[c])
        win.grid.views[c].reset_zoom()
    for c in cams:
        assert np.hypot(*(np.asarray(store.get(c, frame, bird, k)) - px[c])) < 0.2
    live = ctrl.live.points[bird, k]
    assert np.linalg.norm(live - x3) < 5.0  # mm: the triangulation of the two clicks
    assert len(win.scene.live_points) == 1 and np.allclose(win.scene.live_points[0], live)  # in the VTK panel
    assert window_state(win)["live_points_3d"] == 1
    assert s.annotated[frame, bird]  # the timeline lane, through the session's change event

    # template -> propagate -> QA -> a verdict -> export
    with qtbot.waitSignal(tools.runner.finished, timeout=240000) as sig:
        tools.build_template()
    assert sig.args[0] == "template", tools.last_error
    with qtbot.waitSignal(tools.runner.finished, timeout=240000) as sig:
        tools.propagate()
    assert sig.args[0] == "propagate", tools.last_error
    assert (tools.root / "Annotation" / f"{s.sequence.name}.propagation.npz").exists()
    with qtbot.waitSignal(tools.runner.finished, timeout=240000) as sig:
        tools.run_qa()
    assert sig.args[0] == "qa", tools.last_error
    rp = tools.review_panel
    assert rp.table.rowCount() > 0, "QA flagged nothing to review"
    rp.select_row(0)
    assert rp.give_verdict("accept")
    f_flag, b_flag, _ = rp.key()
    assert s.selected_bird == s.birds.index(b_flag) and s.playhead.frame == f_flag  # flag navigation
    assert window_state(win)["verdicts"] == {"accept": 1} and s.verdicts[f_flag].any()
    dlg = tools.open_export()
    dlg.format_box.setCurrentText("coco")
    dlg.out_edit.setText(str(tmp_path / "coco"))
    dlg.labels_only.setChecked(True)  # the sequence has no video
    with qtbot.waitSignal(dlg.runner.finished, timeout=240000):
        dlg.export()
    assert "written to" in dlg.note.text(), dlg.note.text()
    assert list((tmp_path / "coco").rglob("*.json"))
    dlg.close()
    assert tools.save() or tools.doc.history.is_clean
    win.close()
    qapp.processEvents()

    # the command line changes the clicks on disk; the app shows them when reopened
    from pop3d.cli import main as cli

    assert cli(["annotate-sim", str(sequence), "--frames", "5", "--noise-px", "0.3", "--seed", "7"]) == 0
    win = _open(sequence, qtbot)
    cli_frames = window_state(win)["annotated_frames"]
    assert cli_frames[s.birds[0]] != sim_frames and len(cli_frames[s.birds[0]]) == 5
    win.close()
    qapp.processEvents()

    # an edit, then kill -9; reopening restores the edit and keeps the command line's clicks
    r = subprocess.run([sys.executable, "-c", _EDIT_AND_KILL % {"repo": str(REPO), "seq": str(sequence)}],
                       capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert r.returncode == -signal.SIGKILL, r.stderr[-3000:]
    edit = json.loads(r.stdout.strip().splitlines()[-1])
    win = _open(sequence, qtbot)
    tools = win.tools
    assert tools.doc.recovered >= 1
    got = tools.doc.annotations.get(edit["camera"], edit["frame"], edit["bird"], edit["keypoint"])
    assert np.allclose(got, edit["xy"])
    state = window_state(win)
    for b, frames in cli_frames.items():
        assert set(frames) <= set(state["annotated_frames"][b])
    assert edit["frame"] in state["annotated_frames"][s.birds[edit["bird"]]]
    win.close()
    qapp.processEvents()


_EDIT_AND_KILL = textwrap.dedent("""
    import json, os, signal, sys
    sys.path.insert(0, %(repo)r)
    from PySide6 import QtWidgets
    from pop3d.state.session import Session
    from app.__main__ import build_window

    app = QtWidgets.QApplication([])
    win = build_window(Session.open(%(seq)r, predictions=False), (1200, 800), 0, False, "not needed")
    app.processEvents()
    tools = win.tools
    tools.show_docks(True)
    frames = set(tools.doc.annotations.frames())
    frame = next(f for f in range(10, win.session.n_frames) if f not in frames)
    win.session.playhead.frame = frame
    app.processEvents()
    win.session.select_bird(1)
    tools.controller.set_keypoint(2)
    tools.controller.place(0, (123.5, 234.25))
    app.processEvents()
    print(json.dumps({"camera": 0, "frame": frame, "bird": 1, "keypoint": 2, "xy": [123.5, 234.25]}), flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
""")
