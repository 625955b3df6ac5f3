"""Export dialog, species editor and recording wizard, driven like a user (small but real runs)."""

import numpy as np
import pytest
from PySide6 import QtWidgets

from pop3d.species import default_species, read_species

pytestmark = pytest.mark.gui


def test_species_editor_adds_a_keypoint_and_saves_toml(qtbot, tmp_path):
    from app.species_editor import SpeciesEditor

    ed = SpeciesEditor(default_species())
    qtbot.addWidget(ed)
    t = ed.keypoints
    t.insertRow(t.rowCount())
    for c, v in enumerate(["hd_crest", "hd", "#12ab34"]):
        t.setItem(t.rowCount() - 1, c, QtWidgets.QTableWidgetItem(v))
    ed.pairs.insertRow(ed.pairs.rowCount())
    assert ed.check(), ed.message.text()
    path = ed.save(tmp_path / "crested.toml")
    sp = read_species(path)
    assert sp.keypoint_names[-1] == "hd_crest" and sp.keypoints[-1].rgb == (0x12, 0xAB, 0x34)
    assert sp.keypoint_body[-1] == 1 and len(sp.keypoints) == len(default_species().keypoints) + 1
    t.setItem(t.rowCount() - 1, 1, QtWidgets.QTableWidgetItem("wing"))  # no such body
    assert not ed.check() and "wing" in ed.message.text()


def test_export_dialog_previews_counts_and_samples_then_exports(qtbot, tmp_path):
    from app.export_dialog import ExportDialog
    from pop3d.export.demo import demo_source

    src = demo_source(n_frames=60, n_birds=2)
    dlg = ExportDialog(None, tmp_path, sources=[src])
    qtbot.addWidget(dlg)
    dlg.format_box.setCurrentText("coco")
    dlg.out_edit.setText(str(tmp_path / "coco"))
    dlg.every.setValue(5)
    dlg.split_block.setValue(10)
    summary = dlg.preview()
    assert summary is not None, dlg.note.text()
    splits = [dlg.counts.item(r, 0).text() for r in range(dlg.counts.rowCount())]
    assert set(splits) <= {"train", "val", "test"} and len(splits) >= 2
    n_images = sum(int(dlg.counts.item(r, 1).text()) for r in range(dlg.counts.rowCount()))
    assert n_images == sum(v["images"] for v in summary["counts"].values()) > 0
    boxes = [it for it in dlg.samples.ci.items if hasattr(it, "addedItems")]
    assert len(boxes) == 4 and all(len(b.addedItems) == 2 for b in boxes)  # image + its keypoints
    assert not (tmp_path / "coco").exists()  # a preview writes nothing
    dlg.labels_only.setChecked(True)  # the demo source has no video
    with qtbot.waitSignal(dlg.runner.finished, timeout=120000):
        dlg.export()
    assert "written to" in dlg.note.text(), dlg.note.text()
    written = sorted(p.name for p in (tmp_path / "coco").rglob("*.json"))
    assert len(written) >= 2, written  # labels per split + the manifest


def test_wizard_intrinsics_gallery_and_mocap_import(qtbot, tmp_path):
    import cv2

    from app.recording_wizard import RecordingWizard
    from pop3d.synth import synthesize
    from board_views import SPEC, board_image, board_poses, render_view

    folder = tmp_path / "boards"
    folder.mkdir()
    flat = board_image(SPEC.board(), SPEC.squares_x, SPEC.squares_y, SPEC.square_mm)
    rng = np.random.default_rng(2)
    for i, (r, t) in enumerate(zip(*board_poses(12, SPEC.squares_x, SPEC.squares_y, SPEC.square_mm))):
        cv2.imwrite(str(folder / f"view{i}.png"), render_view(flat, r, t, rng=rng))
    wiz = RecordingWizard()
    qtbot.addWidget(wiz)
    wiz.files.boards.addItem(str(folder))  # board views, separate from the recording videos
    wiz.files.out.setText(str(tmp_path / "NewSeq"))
    wiz.intrinsics.run()
    qtbot.waitUntil(lambda: "intrinsics" in wiz.results, timeout=240000)
    res = wiz.results["intrinsics"]["Cam1"]["result"]
    assert res.rms < 1.0 and abs(res.K[0, 0] - 1000.0) < 15
    assert float(wiz.intrinsics.table.item(0, 3).text()) == pytest.approx(res.rms, abs=1e-3)
    assert len(wiz.results["intrinsics"]["Cam1"]["gallery"]) == 6  # thumbnails with corners
    seq = synthesize(tmp_path / "synth", birds=2, seconds=5, seed=2, resolution=(320, 180), video=False,
                     progress=False)
    wiz.files.mocap.setText(str(seq / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv"))
    wiz.mocap_import.run()
    qtbot.waitUntil(lambda: "import" in wiz.results, timeout=120000)
    out = wiz.results["import"]
    data = tmp_path / "NewSeq" / "POP3DAP_Data" / "Data"
    assert (data / "Raw3DTrackingData.csv").exists()
    assert sorted(p.stem for p in data.glob("*.mp")) == sorted(out["birds"]) and len(out["birds"]) == 2
    assert "label swaps repaired" in wiz.mocap_import.report.toPlainText()


def test_wizard_extrinsics_from_a_clicked_marker(qtbot, tmp_path):
    from types import SimpleNamespace

    from app.recording_wizard import RecordingWizard
    from pop3d.calib.extrinsics import points_from_mocap
    from pop3d.mocap.importers import read_mocap
    from pop3d.io.dataset import read_sequence
    from pop3d.synth import synthesize

    seq = read_sequence(synthesize(tmp_path / "synth", birds=1, seconds=5, seed=3, resolution=(640, 360),
                                   video=False, progress=False))
    mocap_path = seq.path / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv"
    cam = seq.cameras[1]
    wiz = RecordingWizard()
    qtbot.addWidget(wiz)
    wiz.files.mocap.setText(str(mocap_path))
    wiz.results["intrinsics"] = {"Cam2": {"result": SimpleNamespace(K=cam.K, dist=cam.dist, size=cam.size)}}
    wiz.results["sync"] = {2: {"result": SimpleNamespace(sync=seq.sync[1])}}
    page = wiz.extrinsics
    page.camera.setValue(2)
    label = f"{seq.birds[0]}_bp1"
    page.marker.setText(label)
    frames = np.arange(5, 145, 10)
    X = points_from_mocap(read_mocap(mocap_path), label, seq.sync[1], frames)
    uv = cam.project(X)
    rng = np.random.default_rng(0)
    for f, p in zip(frames, uv):
        if np.isfinite(p).all():
            page.add_click(int(f), p + rng.normal(0, 0.3, 2))  # the user's clicks, 0.3 px noise
    assert len(page.dots.getData()[0]) == len(page.clicks) >= 8
    out = page.solve()
    assert out is not None, page.result.text()
    assert out.rms_px < 1.0
    # the solved camera puts the marker where the true one does at frames that were not clicked
    other = np.arange(8, 145, 10)
    Xo = points_from_mocap(read_mocap(mocap_path), label, seq.sync[1], other)
    solved = cam.with_pose(out.rvec, out.tvec)
    err = np.hypot(*(solved.project(Xo) - cam.project(Xo)).T)
    assert np.nanmax(err) < 1.5
    # a marker on a walking bird covers little of the volume: the depth is weakly fixed, and the page says so
    assert "volume coverage" in page.result.text() and "more of the volume" in page.result.text()
    assert "rms" in page.result.text()

