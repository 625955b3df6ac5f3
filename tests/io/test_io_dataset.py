"""Reader/writer of the published layout: round trip, quirks, clear errors."""

import numpy as np
import pytest

import pop3d
from pop3d.errors import FormatError, Pop3dError
from pop3d.io.csvtable import read_table

from pop3d.synth.builder import small_sequence


def _eq(a, b, tol):
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmax(np.abs(a - b)) < tol


def test_round_trip_into_dataset_root(tmp_path):
    seq = small_sequence()
    seq_dir = pop3d.write_sequence(seq, tmp_path)
    assert seq_dir == tmp_path / "Pigeon02" / "Sequence7_n02_01072022"
    meta = (tmp_path / "Pop3DMetadata.csv").read_text().splitlines()
    assert meta[0] == "Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects"
    assert meta[1].endswith(",2,01072022,452_0107;54_0107")
    back = pop3d.read_sequence(tmp_path)  # a root with one sequence
    assert back.birds == seq.birds and back.camera_names == ["Cam1", "Cam2", "Cam3", "Cam4"]
    _eq(back.points3d, seq.points3d, 1e-6)
    _eq(back.points2d, seq.points2d, 1e-6)
    _eq(back.bbox, seq.bbox, 1e-6)
    for a, b in zip(back.cameras, seq.cameras):
        assert np.allclose(a.K, b.K) and np.allclose(a.rvec, b.rvec) and a.size == b.size
    assert np.array_equal(back.sync[0].video_frames, [0, 150, 300])
    assert back.metadata["Date"] == "01072022"


def test_published_csv_layout(tmp_path):
    seq = small_sequence(n_frames=4)
    d = pop3d.write_sequence(seq, tmp_path)
    text = (d / "Annotation" / f"{seq.name}-Cam1-Keypoint2D.csv").read_text().splitlines()
    head = text[0].split(",")
    assert head[:4] == ["", "frame", "452_0107_bp1_x", "452_0107_bp1_y"]
    assert len(head) == 2 + 2 * 17 * 2
    assert head[2 + 2 * 4] == "452_0107_bp_leftShoulder_x"
    assert head[2 + 2 * 8] == "452_0107_bp_tail_x" and head[2 + 2 * 9] == "452_0107_hd1_x"
    assert head[2 + 2 * 17 - 2] == "452_0107_hd_rightEye_x"
    assert text[1].startswith("0,0,")
    row3 = text[4].split(",")  # frame 3: head missing -> empty fields
    assert row3[2 + 2 * 9] == ""  # hd1_x of bird 1
    box = (d / "Annotation" / f"{seq.name}-Cam1-BBox.csv").read_text().splitlines()[0]
    assert box == ",frame,452_0107_BBox_x,452_0107_BBox_y,452_0107_BBox_w,452_0107_BBox_h," \
                  "54_0107_BBox_x,54_0107_BBox_y,54_0107_BBox_w,54_0107_BBox_h"


def test_extra_index_columns_are_dropped(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text(",Unnamed: 0.1,Unnamed: 0,frame,a_x\n0,0,0,0,1.5\n1,1,1,1,\n")
    t = read_table(p)
    assert t.columns == ["a_x"] and list(t.frames) == [0, 1]
    assert t.values[0, 0] == 1.5 and np.isnan(t.values[1, 0])


def test_bad_cells_name_file_line_and_column(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text(",frame,a_x,a_y\n0,0,1.0,2.0\n1,1,oops,3.0\n")
    with pytest.raises(FormatError) as e:
        read_table(p)
    assert "bad.csv, line 3, column 'a_x'" in str(e.value) and "oops" in str(e.value)
    p.write_text(",frame,a_x,a_y\n0,0,1.0,2.0\n1,1,3.0\n")
    with pytest.raises(FormatError, match="line 3.*expected 4 fields, found 3"):
        read_table(p)
    p.write_text(",a_x\n0,1\n")
    with pytest.raises(FormatError, match="no 'frame' column"):
        read_table(p)


def test_missing_calibration_is_refused(tmp_path):
    seq = small_sequence(n_frames=3)
    d = pop3d.write_sequence(seq, tmp_path)
    (d / "CalibrationInfo" / f"{seq.name}-Cam2-Extrinsics.p").unlink()
    with pytest.raises(FormatError, match="Cam2-Extrinsics.p.*calibration of Cam2 is missing"):
        pop3d.read_sequence(d)


def test_mismatched_frame_counts_warn_and_pad(tmp_path):
    seq = small_sequence(n_frames=6)
    d = pop3d.write_sequence(seq, tmp_path)
    f = d / "Annotation" / f"{seq.name}-Cam3-Keypoint2D.csv"
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[:-2]) + "\n")
    back = pop3d.read_sequence(d)
    assert back.frame_counts == [6, 6, 4, 6]
    assert any("different frame counts" in p for p in back.problems)
    assert np.isnan(back.points2d[2, 4:]).all()


def test_not_a_sequence_is_a_clear_error(tmp_path):
    with pytest.raises(Pop3dError):
        pop3d.read_sequence(tmp_path / "nope")


def test_relative_paths_resolve(tmp_path, monkeypatch):
    d = pop3d.write_sequence(small_sequence(n_frames=3), tmp_path)
    monkeypatch.chdir(d)
    assert pop3d.read_sequence(".").name == "Sequence7_n02_01072022"


@pytest.mark.parametrize("raw, message", [
    (b"\xef\xbb\xbf", "file is empty"),
    (b"\xef\xbb\xbf\n\n", "file is empty"),
    (b",frame,a_x\n0,0,1.0\n1,1,\xff\xfe\n", "line 3: not UTF-8"),
    (b",frame,a_x\n0,0,1\x00\n", "line 2: contains a NUL byte"),
    (b",frame,a_x,a_x\n0,0,1,2\n", "column 'a_x' appears twice"),
    (b",frame,a_x\n0,-1,1\n", "line 2, column 'frame': frame -1 is outside"),
    (b",frame,a_x\n0,1e30,1\n", "line 2, column 'frame'"),
    (b",frame,a_x\n0,0.5,1\n", "line 2, column 'frame': frame values must be integers"),
    (b",frame,a_x\n0,0,1\n1,1,inf\n", "line 3, column 'a_x': infinite value"),
    (b",frame,a_x\n0,0,\"" + b"9" * 200000 + b"\"\n", "a_x"),
])
def test_malformed_tables_give_one_clear_error(tmp_path, raw, message):
    p = tmp_path / "t.csv"
    p.write_bytes(raw)
    with pytest.raises(FormatError, match=message) as e:
        read_table(p)
    assert str(e.value).startswith(str(p)) and "\n" not in str(e.value)


def test_absurd_frame_number_is_refused_before_allocating(tmp_path):
    seq = small_sequence(n_frames=4)
    d = pop3d.write_sequence(seq, tmp_path)
    f = d / "Annotation" / f"{seq.name}-Cam2-Keypoint2D.csv"
    lines = f.read_text().split("\n")
    lines[3] = "2,99999999," + lines[3].split(",", 2)[2]
    f.write_text("\n".join(lines))
    with pytest.raises(FormatError, match=r"Cam2-Keypoint2D.csv, line 4, column 'frame': frame 99999999 "
                                          r"is far beyond the 4 rows"):
        pop3d.read_sequence(d)
    lines[3] = "2,40," + lines[3].split(",", 2)[2]  # a few dropped rows are fine (reported)
    f.write_text("\n".join(lines))
    back = pop3d.read_sequence(d)
    assert back.n_frames == 41 and any("not consecutive" in p for p in back.problems)


@pytest.mark.parametrize("raw, message", [
    (b"\xef\xbb\xbf", "missing column"),
    (b"Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects\n1,\xff,v,1,01072022,a\n",
     "not UTF-8"),
    (b"Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects\n1,t,v,1,01072022,a\x00\n",
     "line 2"),
    (b"Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects\n1,\"" + b"x" * 200000
     + b"\",v,1,01072022,a\n", "field larger than field limit"),
    (b"Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects\n1,t,v,1,01072022,a,extra\n",
     "line 2: 7 fields, expected 6"),
    (b"Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects\n1,t,v,\xd9\xa1,01072022,a\n",
     "IndividualNum"),
])
def test_malformed_metadata_gives_one_clear_error(tmp_path, raw, message):
    from pop3d.io.metadata import read_metadata

    p = tmp_path / "Pop3DMetadata.csv"
    p.write_bytes(raw)
    with pytest.raises(FormatError, match=message) as e:
        read_metadata(p)
    assert str(e.value).startswith(str(p)) and "\n" not in str(e.value)
