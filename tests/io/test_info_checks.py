"""`pop3d info` reports broken videos, short tables and resolution mismatches."""

import json

import numpy as np
import pytest

import pop3d
from pop3d.bbox import published_bbox
from pop3d.cli import main
from pop3d.io.calibration import write_sidecar
from pop3d.sequence import Sequence
from pop3d.species import default_species
from pop3d.sync import SyncMap
from pop3d.video.testvideo import write_test_video

from pop3d.synth.builder import ring_cameras

SIZE = (320, 180)
TRIAL = "Sequence7_n01_01072022"


def _sequence(n_frames, size=SIZE):
    rng = np.random.default_rng(1)
    sp = default_species()
    p3 = rng.normal(0, 60, size=(n_frames, 1, sp.n_points, 3)) + [0, 0, 180.0]
    cams = ring_cameras(2, size)
    p2 = np.stack([c.project(p3) for c in cams])
    box = np.stack([published_bbox(p2[i], sp.point_is_marker) for i in range(len(cams))])
    sync = [SyncMap(np.array([0, n_frames - 1]), np.array([1.0, 1 + (n_frames - 1) * 100 / 30]))] * 2
    return Sequence(TRIAL, None, sp, ["452_0107"], cams, p3, p2, box, None, sync,
                    [n_frames] * 2, [], {}, [])


def _info(path, capsys):
    capsys.readouterr()
    assert main(["info", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)["problems"]


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("info-videos")
    return {"ok": write_test_video(d / "ok.mp4", 8, SIZE, b_frames=False),
            "big": write_test_video(d / "big.mp4", 8, (640, 360), b_frames=False)}


def _with_videos(tmp_path, videos, n_frames=8):
    d = pop3d.write_sequence(_sequence(n_frames), tmp_path)  # a root with its metadata
    (d / "Videos").mkdir()
    for cam in ("Cam1", "Cam2"):
        (d / "Videos" / f"{TRIAL}-{cam}.mp4").write_bytes(videos["ok"].read_bytes())
    return d


def test_clean_sequence_has_no_problems(tmp_path, videos, capsys):
    d = _with_videos(tmp_path, videos)
    assert _info(d, capsys) == []
    assert main(["info", str(d)]) == 0
    assert "no problems found" in capsys.readouterr().out


@pytest.mark.parametrize("damage, message", [
    (lambda b: b"", "empty (0 bytes)"),
    (lambda b: b"this is not a video\n" * 20, "not an MP4 video"),
    (lambda b: b[: len(b) // 2], "truncated video"),
    (lambda b: b[:4] + b"\x00\x01\x02\x03" + b[8:], "not an MP4 video"),
])
def test_broken_video_is_a_problem(tmp_path, videos, capsys, damage, message):
    d = _with_videos(tmp_path, videos)
    v = d / "Videos" / f"{TRIAL}-Cam2.mp4"
    v.write_bytes(damage(v.read_bytes()))
    problems = _info(d, capsys)
    assert any(p.startswith(f"{TRIAL}-Cam2.mp4: ") and message in p for p in problems), problems
    capsys.readouterr()
    assert main(["info", str(d)]) == 0
    assert "no problems found" not in capsys.readouterr().out
    # a dataset root's quick look sees it too
    seq_root = tmp_path / "other"
    pop3d.write_sequence(_sequence(8), seq_root)
    sd = next(seq_root.glob("Pigeon01/*"))
    (sd / "Videos").mkdir()
    (sd / "Videos" / f"{TRIAL}-Cam1.mp4").write_bytes(v.read_bytes())
    capsys.readouterr()
    assert main(["info", str(seq_root), "--json"]) == 0
    quick = json.loads(capsys.readouterr().out)["sequences"][0]["problems"]
    assert any(message in p for p in quick), quick


def test_short_keypoint3d_and_header_only_bbox_are_problems(tmp_path, capsys):
    d = pop3d.write_sequence(_sequence(181), tmp_path)
    k3 = d / "Annotation" / f"{TRIAL}-Cam1-Keypoint3D.csv"
    k3.write_text("\n".join(k3.read_text().split("\n")[:61]) + "\n")
    box = d / "Annotation" / f"{TRIAL}-Cam2-BBox.csv"
    box.write_text(box.read_text().split("\n")[0] + "\n")
    problems = _info(d, capsys)
    assert any(p.startswith(f"{TRIAL}-Cam1-Keypoint3D.csv: 60 rows for 181 video frames")
               for p in problems), problems
    assert any(p.startswith(f"{TRIAL}-Cam2-BBox.csv: header only, no rows for 181 video frames")
               for p in problems), problems
    # the other cameras' Keypoint3D files are counted too (3D is read from Cam1 only)
    k3.write_text(k3.read_text())
    k3b = d / "Annotation" / f"{TRIAL}-Cam2-Keypoint3D.csv"
    k3b.write_text("\n".join(k3b.read_text().split("\n")[:11]) + "\n")
    assert any(p.startswith(f"{TRIAL}-Cam2-Keypoint3D.csv: 10 rows for 181")
               for p in _info(d, capsys))


def test_video_resolution_differing_from_calibration_is_a_problem(tmp_path, videos, capsys):
    d = _with_videos(tmp_path, videos)
    (d / "Videos" / f"{TRIAL}-Cam1.mp4").write_bytes(videos["big"].read_bytes())
    problems = _info(d, capsys)
    assert any("Cam1: video is 640x360 px but the calibration is for 320x180 px" in p
               for p in problems), problems
    write_sidecar(d, {"image_size": {}})  # no recorded size: the principal point gives it away
    (d / "POP3DAP_Data" / "pop3d_sequence.json").write_text("{}")
    problems = _info(d, capsys)
    assert any(p.startswith("Cam1: principal point (160, 90) px is far from the centre of the "
                            "640x360 video") for p in problems), problems
