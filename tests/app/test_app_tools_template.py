"""Build the template from simulated clicks and propagate from the GUI: the overlays update."""

import numpy as np
import pytest
from PySide6 import QtCore


pytestmark = [pytest.mark.gui, pytest.mark.slow]


@pytest.fixture(scope="module")
def synth_window(qapp, tmp_path_factory):
    """A window (no VTK panel) over a small synthetic sequence without video, part 2 installed."""
    from app.main_window import MainWindow
    from pop3d.state.session import Session
    from pop3d.synth import synthesize

    seq_path = synthesize(tmp_path_factory.mktemp("synth"), birds=2, seconds=5, seed=4, resolution=(320, 180),
                          video=False, progress=False)
    win = MainWindow(Session.open(seq_path), vtk=False)
    win.resize(1400, 900)
    win.show()
    p2 = win.add_tools()
    yield win, p2
    win.close()
    qapp.processEvents()


def _simulated_clicks(p2, n_frames=8, noise_px=0.2, seed=0):
    from pop3d.annotation.store import SetPoints
    from pop3d.pipeline.simulate import choose_frames, read_truth_points, simulate_clicks

    seq = p2.session.sequence
    kp = seq.species.keypoint_point_index
    truth = read_truth_points(seq)[:, :, :, kp]
    with np.load(f"{seq.path}/GroundTruth/visibility.npz") as z:
        vis, ins = z["visibility"], z["in_image"][..., kp]
    rng = np.random.default_rng(seed)
    s = seq.sync[0]
    F = truth.shape[1]
    frames = choose_frames(0, F - 1, n_frames, rng, within=(max(0, s.first), min(s.last, F - 1)))  # as annotate-sim
    return SetPoints(p2.doc.annotations, simulate_clicks(truth, vis, ins, frames, noise_px, rng)), frames, truth


def test_template_from_clicks_then_propagate_updates_the_overlays(qtbot, synth_window):
    win, p2 = synth_window
    s, panel = win.session, p2.annotation_panel
    cmd, frames, truth = _simulated_clicks(p2)
    p2.doc.edits.push(cmd)
    assert set(panel.template_frames()) == set(frames.tolist())
    with qtbot.waitSignal(p2.runner.finished, timeout=120000) as sig:
        qtbot.mouseClick(panel.template_button, QtCore.Qt.MouseButton.LeftButton)
    assert sig.args[0] == "template", p2.last_error
    summary = p2.last_template
    assert summary["placed"] >= summary["keypoints"] // 2
    unc = [panel.template_table.item(r, 1).text() for r in range(panel.template_table.rowCount())]
    assert sum(u.replace(".", "").isdigit() for u in unc) >= 3  # uncertainties in mm are listed
    assert (p2.root / "Data" / f"{s.birds[0]}.template.json").exists()  # saved per bird (bird-day reuse)
    f = int(frames[len(frames) // 2]) + 3
    s.playhead.frame = f
    before = s.points2d[:, f].copy()
    with qtbot.waitSignal(p2.runner.finished, timeout=120000) as sig:
        qtbot.mouseClick(panel.propagate_button, QtCore.Qt.MouseButton.LeftButton)
    assert sig.args[0] == "propagate", p2.last_error
    from pop3d.pipeline.outputs import read_propagation_npz

    prop, _ = read_propagation_npz(p2.root / "Annotation" / f"{s.sequence.name}.propagation.npz")
    fi = int(np.flatnonzero(prop.frames == f)[0])
    sp = s.species
    kp = sp.keypoint_point_index
    new = prop.points2d[:, fi][:, :, kp]  # (C, B, K, 2)
    assert not np.allclose(before[:, :, kp], new, equal_nan=True)  # the session shows new results
    for c, view in enumerate(win.grid.views):
        drawn = view.overlay_points("keypoints") - 0.5
        want = new[c][np.isfinite(new[c]).all(-1)]
        assert len(drawn) == len(want)
        assert np.allclose(np.sort(drawn, 0), np.sort(want, 0), atol=1e-6)
    err = np.hypot(*(new - truth[:, f]).reshape(-1, 2).T)
    assert np.nanmedian(err) < 1.0  # propagated keypoints on the true ones (px, 320x180)
