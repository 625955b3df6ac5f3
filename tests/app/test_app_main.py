"""pop3d-app end to end on a synthetic sequence: the command line, the screenshot, overlays vs truth."""

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.__main__ import demo_key, demo_ready
from app.colors import BACKGROUND

pytestmark = [pytest.mark.gui, pytest.mark.video, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[2]


def _run_app(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "app", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def test_demo_screenshot(app_synth_root, tmp_path, vtk_gl):
    """``--demo --screenshot``: waits for every panel, writes the window with the 3D panel, exits 0."""
    demo = tmp_path / "demo"
    shutil.copytree(app_synth_root, demo)
    (demo / "DONE").write_text(demo_key() + "\n")  # an existing demo of this code is reused, not regenerated
    shot = tmp_path / "shot.png"
    r = _run_app("--demo", "--demo-dir", demo, "--screenshot", shot, "--size", "1400x900", "--timing")
    assert r.returncode == 0, r.stderr[-2000:]
    img = cv2.imread(str(shot))[:, :, ::-1]
    assert img.shape == (900, 1400, 3)
    right = img[60:500, 1000:1380]  # inside the 3D panel
    not_bg = (np.abs(right.astype(int) - BACKGROUND).sum(-1) > 30).mean()
    assert 0.05 < not_bg < 0.98, not_bg  # floor, grid and frusta drawn: not black, not empty
    left = img[60:400, 20:500]
    assert left.std() > 10  # video frames are shown
    assert '"all_panels_s"' in r.stdout


def test_demo_made_by_other_code_is_not_reused(tmp_path):
    """A cached demo is current only when its DONE names this code; an older install's demo is remade."""
    (tmp_path / "DONE").write_text("ok\n")  # what demo-v1 caches of earlier versions hold
    assert not demo_ready(tmp_path)
    (tmp_path / "DONE").write_text("pop3d 0.0 code 0123456789abcdef\n")
    assert not demo_ready(tmp_path)
    (tmp_path / "DONE").write_text(demo_key() + "\n")
    assert demo_ready(tmp_path)
    assert not demo_ready(tmp_path / "missing")


def test_bad_path_is_one_clear_line(tmp_path):
    r = _run_app(tmp_path / "nothing-here", "--screenshot", tmp_path / "x.png")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "pop3d-app:" in r.stderr


def _drawn_vs(win, session, arrays, frames, qtbot):
    """Max |drawn keypoint - arrays| (px) over frames and views, and the drawn count."""
    kp = ~session.species.point_is_marker
    worst, n = 0.0, 0
    for frame in frames:
        session.playhead.frame = frame
        qtbot.waitUntil(lambda: win.grid.all_shown(frame), timeout=20000)
        for c, view in enumerate(win.grid.views):
            drawn = view.overlay_points("keypoints") - 0.5  # scene -> OpenCV px
            pts = arrays[c, frame][:, kp]
            want = pts[np.isfinite(pts).all(-1)]
            assert drawn.shape == want.shape
            worst, n = max(worst, float(np.abs(drawn - want).max(initial=0))), n + len(want)
            assert view.image.shape[:2] == (180, 320)
    return worst, n


def test_overlays_sit_on_the_rendered_birds(app_synth_root, qtbot):
    """The true 2D points (where the synthetic renderer drew the birds) are drawn where they are,
    and the published points the app shows by default agree with them."""
    from app.main_window import MainWindow
    from pop3d.pipeline.simulate import read_truth_points
    from pop3d.state.session import Session

    published = Session.open(app_synth_root)
    truth = read_truth_points(published.sequence, "2d")  # (C, F, B, P, 2) px
    f = min(truth.shape[1], published.n_frames)
    gt = Session(published.sequence, points2d=truth[:, :f])
    for session, arrays in ((gt, truth), (published, published.points2d)):
        win = MainWindow(session, vtk=False, vtk_reason="not needed here")
        qtbot.addWidget(win)
        win.resize(1200, 800)
        win.show()
        try:
            worst, n = _drawn_vs(win, session, arrays, (0, 40, 97), qtbot)
        finally:
            win.close()
        assert n > 20 and worst < 0.05
    err = np.linalg.norm(published.points2d[:, :f] - truth[:, :f], axis=-1)
    assert np.nanmedian(err) < 0.5  # same cameras, frames and birds as the renderer


def test_predictions_load_in_the_background(app_synth_root, qtbot):
    from app.main_window import MainWindow
    from pop3d.state.session import Session

    session = Session.open(app_synth_root, predictions=False)
    assert session.predictions is None
    win = MainWindow(session, vtk=False, vtk_reason="not needed here")
    qtbot.addWidget(win)
    win.show()
    try:
        session.playhead.frame = 30
        qtbot.waitUntil(lambda: win.grid.all_shown(30), timeout=20000)
        assert len(win.grid.views[0].overlay_points("predictions")) == 0
        win.load_predictions_in_background()
        qtbot.waitUntil(lambda: session.predictions is not None, timeout=60000)
        want = session.predictions[0, 30]
        drawn = win.grid.views[0].overlay_points("predictions") - 0.5
        assert np.abs(drawn - want[np.isfinite(want).all(-1)]).max() < 0.05
        assert len(drawn) > 0
    finally:
        win.close()


def test_a_screenshot_waits_for_the_predictions(app_synth_root, tmp_path, vtk_gl):
    """``--screenshot --dump-state`` save the window once the detector predictions (read on a
    thread) are drawn, not whichever came first."""
    import json

    dump = tmp_path / "state.json"
    r = _run_app(app_synth_root, "--frame", 30, "--size", "1200x800", "--screenshot", tmp_path / "shot.png",
                 "--dump-state", dump)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(dump.read_text())["predictions_drawn"] > 0


def test_the_window_is_settled_again_once_slow_predictions_are_drawn(app_synth_root, qtbot, monkeypatch):
    """While the predictions are read the window says so (the screenshot path waits on it), and it
    emits ``settled`` again once they are drawn."""
    import time

    from app.main_window import MainWindow
    from pop3d.state.session import Session

    session = Session.open(app_synth_root, predictions=False)
    read = session.read_predictions
    monkeypatch.setattr(session, "read_predictions", lambda problems: (time.sleep(1.5), read(problems))[1])
    win = MainWindow(session, vtk=False, vtk_reason="not needed here")
    qtbot.addWidget(win)
    win.show()
    try:
        qtbot.waitUntil(win.is_settled, timeout=20000)
        win.load_predictions_in_background()
        assert win.predictions_pending()
        with qtbot.waitSignal(win.settled, timeout=60000):
            qtbot.waitUntil(lambda: not win.predictions_pending(), timeout=60000)
        assert len(win.grid.views[0].overlay_points("predictions")) > 0
    finally:
        win.close()


def test_deferred_3d_panel_is_built_after_the_first_frames(app_synth_root, qtbot, vtk_gl):
    from app.main_window import MainWindow
    from app.scene_panel import ScenePanel
    from pop3d.state.session import Session

    session = Session.open(app_synth_root, predictions=False)
    win = MainWindow(session, defer_scene=True)
    qtbot.addWidget(win)
    win.resize(1200, 800)
    win.show()
    try:
        assert not isinstance(win.scene, ScenePanel) and not win.is_settled()
        qtbot.waitUntil(win.is_settled, timeout=30000)
        assert isinstance(win.scene, ScenePanel) and win.scene.rendered_frame == 0
        assert win.scene.grab_image().mean() > 5
    finally:
        win.close()


def test_dump_state_writes_what_the_window_holds(tmp_path, vtk_gl):
    """``SEQ --screenshot --dump-state``: clicked frames per bird, live 3D points in the deferred
    VTK panel, verdicts, flags and the fingerprints of the workspace files the window loaded."""
    import json

    from pop3d.cli import main as cli
    from pop3d.io.dataset import resolve_sequence_dir
    from pop3d.synth import synthesize

    synthesize(tmp_path / "data", birds=2, seconds=2, seed=5, resolution=(960, 540), video=False, progress=False)
    seq = resolve_sequence_dir(tmp_path / "data")
    assert cli(["annotate-sim", str(seq), "--frames", "3", "--noise-px", "0.5"]) == 0
    from pop3d.review.document import EditDocument
    from pop3d.io.dataset import read_sequence
    from pop3d.workspace import default_root

    sq = read_sequence(seq)
    doc = EditDocument.open(default_root(seq), sq.name, [c.name for c in sq.cameras], sq.birds, sq.species)
    frames, _, st = doc.annotations.arrays()
    doc.close()
    clicked = (st == 1).any(axis=(0, 3))
    frame = int(frames[0])
    shot, dump = tmp_path / "shot.png", tmp_path / "state.json"
    r = _run_app(seq, "--frame", frame, "--size", "1400x900", "--screenshot", shot, "--dump-state", dump)
    assert r.returncode == 0, r.stderr[-2000:]
    state = json.loads(dump.read_text())
    assert state["frame"] == frame and state["selected_bird"] is None and state["scene"] == "vtk"
    assert state["annotated_frames"] == {b: frames[clicked[:, i]].tolist() for i, b in enumerate(sq.birds)}
    assert state["live_points_3d"] > 0  # the clicks of the frame, triangulated, in the 3D panel
    assert state["verdicts"] == {} and state["flags"] == 0
    ann = [fp for p, fp in state["fingerprints"].items() if p.endswith(f"{sq.name}.annotations.csv")]
    assert len(ann) == 1 and ann[0]["sha256"] and ann[0]["size"] > 0
    assert cv2.imread(str(shot)).shape == (900, 1400, 3)
