"""``pop3d synth --raw``: the raw materials of a synthetic recording (mo-cap CSV, board views, clicks)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pop3d.calib import charuco
from pop3d.mocap.vicon import read_vicon_csv
from pop3d.io.pipeline_files import raw_tracking_path, read_raw_tracking
from pop3d.synth.raw import _cameras, _true_markers, nexus_labels

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("raw") / "ds"
    r = subprocess.run([sys.executable, "-m", "pop3d", "synth", out, "--birds", "2", "--seconds", "4",
                        "--seed", "41", "--resolution", "640x360", "--no-video", "--raw", "--no-progress",
                        "--json"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    return Path(s["sequence"]), Path(s["raw"])


def test_layout_and_mocap_csv(session):
    seq, raw = session
    assert raw.parent.name == "raw" and raw.name == seq.name
    assert sorted(p.name for p in (raw / "board").iterdir()) == ["Cam1", "Cam2", "Cam3", "Cam4"]
    assert not (raw / "GroundTruth").exists() and not list(raw.rglob("truth.json"))
    assert not (raw / "videos").exists()  # --no-video: nothing to copy
    nexus = read_vicon_csv(raw / "mocap" / f"{seq.name}.csv")
    published = read_raw_tracking(raw_tracking_path(seq))
    assert nexus.labels == nexus_labels(published.labels, ["%s" % b for b in json.loads(
        (seq / "GroundTruth" / "truth.json").read_text())["birds_ids"]])
    assert "SyncBox:led1" in nexus.labels and all(":" in lab for lab in nexus.labels)
    np.testing.assert_array_equal(nexus.frames, published.frames)
    np.testing.assert_allclose(nexus.points, published.points, atol=1e-3, equal_nan=True)


def test_nexus_labels_keep_bird_ids_with_underscores():
    assert nexus_labels(["452_0107_bp1", "SyncBox_led1", "452_0107_hd4"], ["452_0107"]) == \
        ["452_0107:bp1", "SyncBox:led1", "452_0107:hd4"]


def test_board_views_give_the_true_lens(session):
    seq, raw = session
    cam = _cameras(json.loads((seq / "GroundTruth" / "truth.json").read_text()))[2]
    spec = charuco.BoardSpec()
    dets, size, n = charuco.detect_source(raw / "board" / cam.name, spec)
    res = charuco.calibrate_intrinsics(dets, spec, size)
    assert n == 30 and len(dets) >= 25 and size == cam.size
    assert abs(res.K[0, 0] / cam.K[0, 0] - 1) < 0.002
    assert np.hypot(*(res.K[:2, 2] - cam.K[:2, 2])) < 1.5


def test_clicks_spread_with_one_px_noise(session):
    seq, raw = session
    truth = json.loads((seq / "GroundTruth" / "truth.json").read_text())
    cams = {c.name: c for c in _cameras(truth)}
    rows = list(csv.DictReader((raw / "marker_clicks.csv").open()))
    assert list(rows[0]) == ["camera", "frame", "subject", "marker", "x", "y"]
    from pop3d.species import default_species

    birds = truth["birds_ids"]
    markers, names = _true_markers(seq, default_species(), birds)
    n_frames = markers.shape[0]
    for name, cam in cams.items():
        mine = [r for r in rows if r["camera"] == name]
        assert len(mine) == 30
        f = np.array([int(r["frame"]) for r in mine])
        xy = np.array([[float(r["x"]), float(r["y"])] for r in mine])
        true = np.array([cam.project(markers[int(r["frame"]), birds.index(r["subject"]), names.index(r["marker"])])
                         for r in mine])
        err = np.linalg.norm(xy - true, axis=1)
        assert 0.5 < np.median(err) < 2.0 and err.max() < 5.0        # 1 px per axis
        assert np.ptp(f) > 0.6 * n_frames                              # over the recording
        seen = cam.project(markers.reshape(-1, 3))
        seen = seen[np.all((seen >= 0) & (seen < cam.size), axis=1)]
        assert np.all(np.ptp(xy, axis=0) > 0.6 * np.ptp(seen, axis=0))  # over the part of the image with birds
