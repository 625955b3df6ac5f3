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

from pop3d.synth.builder import small_sequence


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


def _n6000(tmp_path, entry, info=None):
    p = tmp_path / "Train-3D.json"
    p.write_text(json.dumps({"info": info or {"Keypoints": ["hd_beak"]}, "Annotations": [entry]}))
    return p


@pytest.mark.parametrize("entry, message", [
    ({"Image-ID": 0, "BirdID": "452_0107"}, r"BirdID must be a list of strings"),
    ({"Image-ID": "x", "BirdID": ["a"]}, "Image-ID must be a non-negative integer"),
    ({"Image-ID": 1.5, "BirdID": ["a"]}, "Image-ID"),
    ({"Image-ID": 0, "BirdID": ["a"], "Keypoint3D": {"a": {"hd_beak": {"x": 1}}}}, "a/hd_beak: expected a list"),
    ({"Image-ID": 0, "BirdID": ["a"], "Keypoint3D": {"a": {"hd_beak": [[1], [2], [3]]}}}, "list of 3 numbers"),
    ({"Image-ID": 0, "BirdID": ["a"], "Keypoint3D": {"a": {"hd_beak": [True, 1, 2]}}}, "list of 3 numbers"),
    ({"Image-ID": 0, "BirdID": ["a"], "Keypoint3D": ["a"]}, "must be a JSON object"),
    ({"Image-ID": 0, "BirdID": ["a"], "CameraData": {"CamName": "Cam1"}}, "CameraData must be a list"),
    ({"Image-ID": 0, "BirdID": ["a"], "CameraData": [{"CamName": 3}]}, "CamName and Path must be strings"),
    ({"Image-ID": 0, "BirdID": ["a"], "CameraData": [{"BBox": {"a": [1, 2, 3]}}]}, "BBox of 'a'"),
    ("entry", r"Annotations\[0\] must be a JSON object"),
])
def test_n6000_type_confusion_gives_one_clear_error(tmp_path, entry, message):
    with pytest.raises(FormatError, match=message) as e:
        pop3d.read_n6000(_n6000(tmp_path, entry))
    assert "\n" not in str(e.value) and "Train-3D.json" in str(e.value)


def test_n6000_bad_bytes_and_numbers(tmp_path):
    p = tmp_path / "a.json"
    for raw, message in [(b'{"info": {}, "Annotations": ["\xff"]}', "not UTF-8"),
                         (b"[" * 100000 + b"]" * 100000, "not valid JSON"),
                         (b'{"info": {"Keypoints": [1]}, "Annotations": []}', "info.Keypoints"),
                         (b'{"info": [], "Annotations": []}', "info must be a JSON object"),
                         (b'{"info": {}, "Annotations": {}}', "Annotations must be a list"),
                         (b'{"info": {"Keypoints": ["k"]}, "Annotations": [{"Image-ID": 0, "BirdID": '
                          b'["a"], "Path": "p", "Keypoint2D": {"a": {"k": [Infinity, 1]}}}]}',
                          "not a finite number"),
                         (b'{"info": {"Keypoints": ["k"]}, "Annotations": [{"Image-ID": 0, "BirdID": '
                          b'["a"], "Path": "p", "Keypoint2D": {"a": {"k": [1e400, 1]}}}]}', "finite")]:
        p.write_bytes(raw)
        with pytest.raises(FormatError, match=message):
            pop3d.read_n6000(p)
    # NaN and null are missing values, as Python's json writes them
    p.write_bytes(b'{"info": {"Keypoints": ["k"]}, "Annotations": [{"Image-ID": 0, "BirdID": ["a"], '
                  b'"Path": "p", "Keypoint2D": {"a": {"k": [NaN, null]}}}]}')
    assert np.isnan(pop3d.read_n6000(p).images[0].views[0]["keypoints2d"]).all()


def test_side_file_text_is_split_at_newlines_only_and_must_be_utf8(tmp_path):
    q = tmp_path / "b.customFeatures.txt"
    q.write_text("b_hd_beak=1,2,3\u2028b_hd_nose=4,5,6\n", encoding="utf-8")
    with pytest.raises(FormatError, match="line 1: expected"):
        read_custom_features(q)
    q.write_bytes(b"b_hd_beak=1,2,\xff\n")
    with pytest.raises(FormatError, match="not UTF-8"):
        read_custom_features(q)
    q.write_text("b_hd_beak=1,2,inf\n")
    with pytest.raises(FormatError, match="line 1: value 'inf' is not a finite number"):
        read_custom_features(q)
    q.write_text("b_hd_beak=1,2,3\nb_hd_beak=1,2,4\n")
    with pytest.raises(FormatError, match="line 2: keypoint 'b_hd_beak' is defined twice"):
        read_custom_features(q)
    m = tmp_path / "b.mp"
    m.write_text("b_hd1_x=1\nb_hd1_y=nan\nb_hd1_z=3\n")
    with pytest.raises(FormatError, match="line 2: value 'nan' is not a finite number"):
        read_marker_template(m)


@pytest.mark.parametrize("frames, message", [
    ([1, 2, 2, 3], "line 4, column 'Frame': frame numbers do not increase \\(2 then 2: a repeated frame\\)"),
    ([1, 3, 2, 4], "line 4, column 'Frame': frame numbers do not increase \\(3 then 2: unsorted\\)"),
])
def test_unsorted_or_repeated_mocap_frames_are_refused(tmp_path, frames, message):
    from pop3d.mocap.vicon import read_vicon_csv, write_vicon_csv

    m = MocapData(["a_hd1"], np.ones((4, 1, 3)), frames)
    with pytest.raises(FormatError, match=message):
        read_raw_tracking(write_raw_tracking(tmp_path / "Raw3DTrackingData.csv", m))
    m = MocapData(["s:hd1"], np.ones((4, 1, 3)), frames)
    with pytest.raises(FormatError, match="line 8, column 'Frame': frame numbers do not increase"):
        read_vicon_csv(write_vicon_csv(tmp_path / "v.csv", m))


def _vicon_lines(tmp_path, n=6):
    from pop3d.mocap.vicon import write_vicon_csv

    m = MocapData(["s:hd1"], np.arange(n * 3, dtype=float).reshape(n, 1, 3), np.arange(1, n + 1))
    return write_vicon_csv(tmp_path / "v.csv", m).read_text().split("\n")


def test_vicon_blank_line_or_line_separator_inside_data_is_refused(tmp_path):
    from pop3d.mocap.vicon import read_vicon_csv

    lines = _vicon_lines(tmp_path)  # rows: 0 section, 1 rate, 2 names, 3 axes, 4 units, 5.. data
    p = tmp_path / "v.csv"
    p.write_text("\n".join(lines[:7] + [""] + lines[7:]))
    with pytest.raises(FormatError, match="line 8: blank line inside the Trajectories data "
                                          "\\(data continues at line 9\\)"):
        read_vicon_csv(p)
    p.write_text("\n".join(lines[:7] + [lines[7] + "\u2028" + lines[8]] + lines[9:]))
    with pytest.raises(FormatError, match="not a number"):
        read_vicon_csv(p)
    # a blank line before another section (or the end) still ends the data
    p.write_text("\n".join(lines[:-1] + ["", "Model Outputs", "100", "", "Frame,Sub Frame", ""]))
    assert read_vicon_csv(p).n_frames == 6
    p.write_text("\n".join(lines[:5]) + "\n")
    with pytest.raises(FormatError, match="no data rows"):
        read_vicon_csv(p)
