"""The recording wizard driven through every page on a small ``pop3d synth --raw`` session: it writes the
same files as ``pop3d assemble`` (same names, same numbers), the LED box is dragged on the first frame,
board views and recording videos are separate inputs, errors show on the page, Cancel writes nothing."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
from PySide6 import QtWidgets

from pop3d.io.calibration import read_sidecar
from pop3d.pickles import load_pickle
from cli_runner import run_command as _cli

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A 10 s, 1-bird, 640x360 session with its raw materials, assembled once by the command."""
    work = tmp_path_factory.mktemp("wizard")
    r = _cli("synth", work / "ds", "--birds", "1", "--seconds", "10", "--seed", "61", "--resolution", "640x360",
             "--raw", "--no-progress", "--json")
    assert r.returncode == 0, r.stderr
    raw = Path(json.loads(r.stdout)["raw"])
    r = _cli("assemble", raw, "--out", work / "cli", "--json")
    assert r.returncode == 0, r.stderr
    return raw, Path(json.loads(r.stdout)["sequence"]), work


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def _fill(wiz, raw: Path, out: Path) -> None:
    f = wiz.files
    for v in sorted((raw / "videos").glob("*.mp4")):
        f.videos.addItem(str(v))
    for b in sorted((raw / "board").iterdir()):
        f.boards.addItem(str(b))
    f.mocap.setText(str(next((raw / "mocap").glob("*.csv"))))
    f.clicks.setText(str(raw / "marker_clicks.csv"))
    f.out.setText(str(out))


def _wait_done(qtbot, wiz, timeout=600000):
    qtbot.waitUntil(lambda: not wiz.runner.is_running(), timeout=timeout)


def test_wizard_writes_what_assemble_writes(qtbot, session):
    from app.recording_wizard import RecordingWizard

    raw, cli_seq, work = session
    wiz = RecordingWizard()
    qtbot.addWidget(wiz)
    wiz.show()
    _fill(wiz, raw, work / "gui")
    assert wiz.files.sources() != wiz.files.board_sources()  # two separate inputs
    titles = []
    wiz.restart()
    while True:
        page = wiz.currentPage()
        titles.append(page.title())
        if page is wiz.led:
            assert wiz.led.image.image.shape[:2] == (360, 640)  # the first frame of Cam1's video
            box = read_sidecar(cli_seq)["assembly"]
            led = next(r["led_box"] for r in box if r["step"] == "sync" and r["camera"] == "Cam1")
            wiz.led.set_box(led)  # the user drags the rectangle over the LED
            assert wiz.led.box() == tuple(led)
            wiz.led.roi.setPos([led[0] + 0.4, led[1] - 0.3])  # a drag lands between pixels: snapped
            assert wiz.led.box() == tuple(led)
            wiz.led.camera.setCurrentIndex(1)  # another view: its own box, found automatically here
            assert wiz.led.auto.isChecked() and not wiz.led.roi.isVisible()
            wiz.led.camera.setCurrentIndex(0)
            assert not wiz.led.auto.isChecked() and wiz.led.box() == tuple(led)
            assert wiz.led.led_boxes() == {"Cam1": tuple(led), "Cam2": "auto", "Cam3": "auto", "Cam4": "auto"}
        if page is wiz.sync:
            wiz.sync.run()  # the drawn box, the sync object found in the mo-cap
            _wait_done(qtbot, wiz)
            assert f"led_box [{' '.join(map(str, led))}]" in wiz.sync.summary.text(), wiz.sync.summary.text()
            assert "n_pairs 3" in wiz.sync.summary.text()
        if page is wiz.assemble:
            assert not page.isComplete()
            page.run()
            _wait_done(qtbot, wiz)
            assert page.result is not None, page.error.text()
            assert page.isComplete() and "wrote" in page.report.toPlainText()
            assert "extrinsics Cam4" in page.report.toPlainText()
            break
        wiz.next()
    assert len(titles) == 7 and QtWidgets.QApplication.activeModalWidget() is None
    gui_seq = wiz.assemble.result.seq_dir
    assert gui_seq.relative_to(work / "gui") == cli_seq.relative_to(work / "cli")
    assert _files(work / "gui") == _files(work / "cli")
    for p in sorted(cli_seq.rglob("*.p")):
        a, b = load_pickle(p), load_pickle(gui_seq / p.relative_to(cli_seq))
        if p.name.endswith("SyncArray.p"):
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])
        else:
            for x, y in zip(a, b) if isinstance(a, (tuple, list)) else [(a, b)]:
                np.testing.assert_allclose(np.asarray(x, float), np.asarray(y, float), rtol=1e-6, atol=1e-6)
    for name in ("POP3DAP_Data/Data/Raw3DTrackingData.csv", "POP3DAP_Data/species.toml"):
        assert (gui_seq / name).read_bytes() == (cli_seq / name).read_bytes()
    for mp in (cli_seq / "POP3DAP_Data" / "Data").glob("*.mp"):
        assert (gui_seq / mp.relative_to(cli_seq)).read_text() == mp.read_text()
    assert (work / "gui" / "Pop3DMetadata.csv").read_text() == (work / "cli" / "Pop3DMetadata.csv").read_text()


def test_wizard_errors_on_the_page_and_cancel_writes_nothing(qtbot, session, tmp_path):
    from app.recording_wizard import RecordingWizard

    raw, _, _ = session
    wiz = RecordingWizard()
    qtbot.addWidget(wiz)
    _fill(wiz, raw, tmp_path / "out")
    wiz.files.mocap.setText(str(tmp_path / "missing.csv"))
    wiz.assemble.run()
    assert "missing.csv" in wiz.assemble.error.text() and not wiz.runner.is_running()
    # a step that refuses: too few clicks (the reason is on the page, no dialog)
    clicks = tmp_path / "few.csv"
    clicks.write_text("".join((raw / "marker_clicks.csv").read_text().splitlines(keepends=True)[:4]))
    _fill(wiz, raw, tmp_path / "out")  # every video twice now
    wiz.assemble.run()
    assert "two videos for Cam1" in wiz.assemble.error.text() and not wiz.runner.is_running()
    wiz.files.videos.clear()
    wiz.files.boards.clear()
    _fill(wiz, raw, tmp_path / "out")
    wiz.files.clicks.setText(str(clicks))
    wiz.assemble.run()
    _wait_done(qtbot, wiz)
    assert "clicks (need" in wiz.assemble.error.text() and wiz.assemble.result is None
    assert QtWidgets.QApplication.activeModalWidget() is None
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").rglob("*.p"))
    # Cancel: the job stops at its next step and nothing is written
    wiz.files.clicks.setText(str(raw / "marker_clicks.csv"))
    wiz.assemble.run()
    qtbot.waitUntil(lambda: "intrinsics" in wiz.job_bar.label.text(), timeout=60000)
    wiz.job_bar.cancel_button.click()
    _wait_done(qtbot, wiz)
    assert "cancelled" in wiz.job_bar.label.text() and wiz.assemble.result is None
    # "cancelled" means stopped: no assembly thread is left running (one left inside OpenCV at exit aborts)
    assert not [t for t in threading.enumerate() if t.name == "assemble"]
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").rglob("*.p"))
