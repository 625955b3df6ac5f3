"""Mo-cap importers: Vicon Nexus CSV and C3D round trips and bad input."""

import numpy as np
import pytest

from pop3d.mocap.c3d import read_c3d, write_c3d
from pop3d.mocap.vicon import read_vicon_csv, write_vicon_csv
from pop3d.errors import FormatError
from pop3d.mocap import MocapData


def _mocap(t=50, first=17):
    rng = np.random.default_rng(3)
    pts = rng.normal(0, 500, (t, 3, 3))
    pts[5:9, 1] = np.nan
    pts[0, 2] = np.nan
    return MocapData(["452_0107:bp1", "452_0107:bp2", "sync:LED1"], pts,
                     np.arange(first, first + t), 100.0)


NEXUS = """\
,,,,,,,,
,,,,,,,,
Devices
1000
,,Imported AMTI Force Plate #1 - Force,,
Frame,Sub Frame,Fx,Fy,Fz
,,N,N,N
1,0,0.1,0.2,0.3
1,1,0.1,0.2,0.3

Trajectories
100
,,bird:bp1,,,bird:bp2,,
Frame,Sub Frame,X,Y,Z,X,Y,Z
,,mm,mm,mm,mm,mm,mm
3,0,1.5,2.5,3.5,,,
4,0,1.6,2.6,3.6,10,20,30

Segments
100
,,bird:root,,
Frame,Sub Frame,RX,RY,RZ
,,deg,deg,deg
3,0,1,2,3
"""


def test_nexus_with_other_sections(tmp_path):
    p = tmp_path / "trial.csv"
    p.write_text(NEXUS)
    m = read_vicon_csv(p)
    assert m.labels == ["bird:bp1", "bird:bp2"] and m.rate == 100.0 and m.first_frame == 3
    assert m.points.shape == (2, 2, 3)
    assert np.isnan(m.points[0, 1]).all() and np.allclose(m.points[1, 1], [10, 20, 30])
    assert np.allclose(m.points[0, 0], [1.5, 2.5, 3.5])


def test_vicon_round_trip(tmp_path):
    m = _mocap()
    p = write_vicon_csv(tmp_path / "out.csv", m, extra_sections=True)
    back = read_vicon_csv(p)
    assert back.labels == m.labels and back.first_frame == 17 and back.rate == 100
    np.testing.assert_array_equal(back.frames, m.frames)
    np.testing.assert_allclose(back.points, m.points, equal_nan=True)


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("Trajectories\n100", "Trajectories\nabc"), "rate"),
    (lambda s: s.replace("Trajectories\n100", "Trajectories\n-100"), "positive"),
    (lambda s: s.replace("Trajectories", "Trajectorie"), "no 'Trajectories' section"),
    (lambda s: s.replace("4,0,1.6", "4,0,x1.6"), "not a number"),
    (lambda s: s.replace("4,0,1.6", "2,0,1.6"), "do not increase"),
    (lambda s: s.replace("mm,mm,mm,mm,mm,mm", "in,in,in,in,in,in"), "unit"),
])
def test_vicon_bad_input(tmp_path, edit, message):
    p = tmp_path / "bad.csv"
    p.write_text(edit(NEXUS))
    with pytest.raises(FormatError, match=message) as exc:
        read_vicon_csv(p)
    assert "bad.csv" in str(exc.value)


def test_vicon_expected_rate(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text(NEXUS)
    with pytest.raises(FormatError, match="expected 120 Hz"):
        read_vicon_csv(p, rate=120)


def test_c3d_round_trip(tmp_path):
    m = _mocap(first=70001)
    p = write_c3d(tmp_path / "t.c3d", m)
    back = read_c3d(p)
    assert back.labels == m.labels and back.rate == 100.0 and back.first_frame == 70001
    np.testing.assert_allclose(back.points, m.points, equal_nan=True, atol=1e-3)


def test_c3d_header_first_frame(tmp_path):
    import ezc3d
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [200]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("a",)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    pts = np.ones((4, 1, 4))
    pts[:3, 0, :] = 0.5
    c["data"]["points"] = pts
    c["header"]["points"]["first_frame"] = 9  # 0-based in ezc3d: file frame 10
    c.write(str(tmp_path / "h.c3d"))
    back = read_c3d(tmp_path / "h.c3d")
    assert back.first_frame == 10 and back.rate == 200
    np.testing.assert_allclose(back.points, 500.0)


def test_c3d_corrupt(tmp_path):
    m = _mocap()
    good = write_c3d(tmp_path / "t.c3d", m).read_bytes()
    (tmp_path / "junk.c3d").write_bytes(b"hello" * 300)
    (tmp_path / "short.c3d").write_bytes(good[:700])
    for name in ("junk.c3d", "short.c3d"):
        with pytest.raises(FormatError, match=name):
            read_c3d(tmp_path / name)
    with pytest.raises(FormatError, match="not found"):
        read_c3d(tmp_path / "none.c3d")


def test_read_mocap_dispatch_and_rate(tmp_path):
    from pop3d.mocap.importers import read_mocap
    from pop3d.io.pipeline_files import write_raw_tracking

    m = _mocap()
    write_c3d(tmp_path / "a.c3d", m)
    write_vicon_csv(tmp_path / "a.csv", m)
    write_raw_tracking(tmp_path / "raw.csv", MocapData(["b_bp1"], m.points[:, :1], m.frames, 100.0))
    assert read_mocap(tmp_path / "a.c3d").labels == m.labels
    assert read_mocap(tmp_path / "a.csv").first_frame == 17
    assert read_mocap(tmp_path / "raw.csv").labels == ["b_bp1"]
    with pytest.raises(FormatError, match="expected 120 Hz"):
        read_mocap(tmp_path / "a.c3d", rate=120)
    with pytest.raises(FormatError, match="unknown mo-cap format"):
        read_mocap(tmp_path / "a.trc")


def test_c3d_rotations_passed_through(tmp_path):
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("a",)
    c["data"]["points"] = np.ones((4, 1, 3))
    c.add_parameter("ROTATION", "LABELS", ["body"])
    c.add_parameter("ROTATION", "RATE", [100.0])
    rot = np.tile(np.eye(4)[:, :, None, None], (1, 1, 1, 3))
    rot[0, 3, 0, 1] = 12.5                       # translation x of frame 1
    c["data"]["rotations"] = rot
    c.write(str(tmp_path / "r.c3d"))
    back = read_c3d(tmp_path / "r.c3d")
    assert back.extra["rotation_labels"] == ["body"] and back.extra["rotations"].shape == (3, 1, 4, 4)
    np.testing.assert_allclose(back.extra["rotations"][0, 0], np.eye(4))
    assert back.extra["rotations"][1, 0, 0, 3] == 12.5


def test_c3d_truncated_inside_the_data_is_refused(tmp_path):
    """ezc3d pads a short file and rewrites its frame count: pop3d checks the raw header."""
    m = _mocap()
    good = write_c3d(tmp_path / "t.c3d", m).read_bytes()
    from pop3d.mocap.c3d import read_c3d_header

    h = read_c3d_header(tmp_path / "t.c3d")
    end = (h["data_start"] - 1) * 512 + m.points.shape[0] * m.points.shape[1] * 16
    for cut in (end - 16, (h["data_start"] - 1) * 512 + 40):
        (tmp_path / "cut.c3d").write_bytes(good[:cut])
        with pytest.raises(FormatError, match=r"cut\.c3d: file is truncated"):
            read_c3d(tmp_path / "cut.c3d")


def test_c3d_label_that_is_not_text(tmp_path):
    m = MocapData(["zzbeak", "tail"], np.ones((3, 2, 3)), np.arange(1, 4), 100.0)
    data = write_c3d(tmp_path / "l.c3d", m).read_bytes()
    i = data.find(b"zzbeak")
    (tmp_path / "bad.c3d").write_bytes(data[:i] + b"\xff\xfe" + data[i + 2:])
    with pytest.raises(FormatError, match=r"bad\.c3d, column 'POINT:LABELS': entry 1 is not valid text"):
        read_c3d(tmp_path / "bad.c3d")


def test_c3d_written_frame_fields_are_int16(tmp_path):
    import ezc3d

    write_c3d(tmp_path / "t.c3d", _mocap(first=70001))
    trial = ezc3d.c3d(str(tmp_path / "t.c3d"))["parameters"]["TRIAL"]
    for name in ("ACTUAL_START_FIELD", "ACTUAL_END_FIELD"):
        assert trial[name]["type"] == 2  # INT (int16), as Vicon writes it; 4 would be FLOAT
    assert [int(v) & 0xFFFF for v in trial["ACTUAL_START_FIELD"]["value"]] == [70001 & 0xFFFF, 1]
