"""Pipeline side files, the N6000 JSON and `pop3d info`."""

import json
import subprocess
import sys

import numpy as np
import pytest

import pop3d
from pop3d.errors import FormatError
from pop3d.io.pipeline_files import (read_custom_features, read_marker_template, read_raw_tracking,
                                     write_custom_features, write_marker_template,
                                     write_raw_tracking)
from pop3d.mocap import MocapData

from _factory import small_sequence


def test_raw_tracking_round_trip_keeps_vicon_frame_numbers(tmp_path):
    pts = np.arange(4 * 2 * 3, dtype=float).reshape(4, 2, 3)
    pts[1, 0] = np.nan
    m = MocapData(["452_0107_hd1", "452_0107_hd2"], pts, np.arange(101, 105))
    p = write_raw_tracking(tmp_path / "Raw3DTrackingData.csv", m)
    assert p.read_text().splitlines()[0] == "Frame,452_0107_hd1_x,452_0107_hd1_y,452_0107_hd1_z," \
                                            "452_0107_hd2_x,452_0107_hd2_y,452_0107_hd2_z"
    back = read_raw_tracking(p)
    assert back.labels == m.labels and back.first_frame == 101 and back.rate == 100
    assert np.allclose(back.points, pts, equal_nan=True)


def test_raw_tracking_rejects_broken_triplets(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("Frame,a_x,a_y,b_z\n1,0,0,0\n")
    with pytest.raises(FormatError, match="not one marker's _x,_y,_z"):
        read_raw_tracking(p)


def test_templates_round_trip_and_reference_marker_rule(tmp_path):
    mk = {"hd1": [1.5, -2.0, 3.25], "hd2": [0, 0, 0], "hd10": [9, 9, 9]}
    p = write_marker_template(tmp_path / "452_0107.mp", "452_0107", mk)
    assert p.read_text().splitlines()[0] == "452_0107_hd1_x=1.5"
    back = read_marker_template(p)
    assert np.allclose(back["hd1"], mk["hd1"]) and set(back) == set(mk)
    # the reference rule (token search) must not confuse hd1 with hd10
    ref = read_marker_template(p, markers=["hd1", "hd10"])
    assert np.allclose(ref["hd1"], mk["hd1"]) and np.allclose(ref["hd10"], mk["hd10"])
    kp = {"hd_beak": [10.0, 0.5, -3.0], "bp_tail": [-150.0, 0, 0]}
    p = write_custom_features(tmp_path / "452_0107.customFeatures.txt", "452_0107", kp)
    assert p.read_text().splitlines()[0] == "452_0107_hd_beak=10.0,0.5,-3.0"
    assert np.allclose(read_custom_features(p, "452_0107")["bp_tail"], kp["bp_tail"])


def test_malformed_template_line_is_reported_not_swallowed(tmp_path):
    p = tmp_path / "b.customFeatures.txt"
    p.write_text("b_hd_beak=1,2,3\nb_hd_nose=1,2\n")
    with pytest.raises(FormatError, match="line 2.*expected 3 coordinates"):
        read_custom_features(p)


def test_read_n6000_3d_json(tmp_path):
    entry = {"Image-ID": 0, "BirdID": ["452_0107"],
             "Keypoint3D": {"452_0107": {"bp_leftShoulder": [517.098, 3122.467, 169.669],
                                         "hd_beak": [1, 2, 3]}},
             "CameraData": [{"CamName": "Cam1", "Path": "Train/Cam1/S-F1.jpg",
                             "BBox": {"452_0107": [2807.544, 71.653, 2972.207, 271.009]},
                             "Keypoint2D": {"452_0107": {"bp_leftShoulder": [2912.207, 166.132]}}}]}
    data = {"info": {"Keypoints": ["hd_beak", "bp_leftShoulder"], "TotalImages": 1},
            "Annotations": [entry]}
    p = tmp_path / "Train-3D.json"
    p.write_text(json.dumps(data))
    ds = pop3d.read_n6000(p)
    assert ds.kind == "3D" and ds.keypoints == ["hd_beak", "bp_leftShoulder"]
    im = ds.images[0]
    assert im.keypoints3d[0, 1] == pytest.approx([517.098, 3122.467, 169.669])
    v = im.views[0]
    assert v["camera"] == "Cam1" and v["keypoints2d"][0, 1] == pytest.approx([2912.207, 166.132])
    assert np.isnan(v["keypoints2d"][0, 0]).all() and v["bbox"][0, 2] == pytest.approx(2972.207)


def test_info_command_prints_summary_and_problems(tmp_path):
    seq = small_sequence(n_frames=5)
    d = pop3d.write_sequence(seq, tmp_path)
    r = subprocess.run([sys.executable, "-m", "pop3d", "info", str(tmp_path), "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    quick = json.loads(r.stdout)["sequences"][0]  # a root: a quick look without parsing tables
    assert quick["quick"] and [c["frames"] for c in quick["cameras"]] == [5, 5, 5, 5]
    assert quick["birds"] == ["452_0107", "54_0107"] and quick["problems"] == []
    r = subprocess.run([sys.executable, "-m", "pop3d", "info", str(tmp_path), "--json", "--full"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)["sequences"][0]
    assert s["birds"] == ["452_0107", "54_0107"] and s["frames"] == 5
    assert [c["frames"] for c in s["cameras"]] == [5, 5, 5, 5]
    assert s["missing_3d_fraction"]["452_0107"]["hd"] == pytest.approx(0.2)
    r = subprocess.run([sys.executable, "-m", "pop3d", "info", str(d / "nothing")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "no such file" in r.stderr


def test_atomic_write_gives_normal_permissions_and_keeps_old_file_on_error(tmp_path):
    import os

    from pop3d.atomic import atomic_write, write_text

    p = write_text(tmp_path / "a.txt", "old")
    mask = os.umask(0)
    os.umask(mask)
    assert (p.stat().st_mode & 0o777) == (0o666 & ~mask)
    with pytest.raises(RuntimeError):
        with atomic_write(p) as fh:
            fh.write("half")
            raise RuntimeError("disk full")
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]  # no temp file left
