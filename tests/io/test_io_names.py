"""Names that become paths are checked at every reader; hostile names write nothing outside."""

import json
import os

import numpy as np
import pytest

import pop3d
from pop3d.mocap.vicon import read_vicon_csv, write_vicon_csv
from pop3d.cli import main
from pop3d.errors import FormatError, SpeciesError
from pop3d.io.metadata import read_metadata
from pop3d.io.pipeline_files import read_custom_features, read_raw_tracking
from pop3d.mocap import MocapData
from pop3d.species import read_species

from pop3d.synth.builder import small_sequence

EVIL = "../../../../x/b"
HEADER = "Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects\n"


def _one_line(exc) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_metadata_subjects_are_checked_with_line_and_column(tmp_path):
    p = tmp_path / "Pop3DMetadata.csv"
    p.write_text(HEADER + "1,t,v,2,01072022,452_0107;54_0107\n"
                 f"2,t,v,2,01072022,452_0107;{EVIL}\n")
    with pytest.raises(FormatError) as e:
        read_metadata(p)
    msg = _one_line(e)
    assert "Pop3DMetadata.csv, line 3, column 'Subjects'" in msg and "'../../../../x/b'" in msg
    p.write_text(HEADER + "1,t,v,1,01072022," + "7" * 300 + "\n")
    with pytest.raises(FormatError, match="longer than 100 bytes"):
        read_metadata(p)
    p.write_text(HEADER + "1/../..,t,v,1,01072022,452_0107\n")
    with pytest.raises(FormatError, match="column 'Sequence'"):
        read_metadata(p)
    p.write_text(HEADER + "1,t,v,2,01072022,452_0107;452_0107\n")
    with pytest.raises(FormatError, match="twice"):
        read_metadata(p)


def test_real_ids_stay_valid(tmp_path):
    p = tmp_path / "Pop3DMetadata.csv"
    p.write_text(HEADER + "12,synthetic_07072022_01,C0001,2,07072022,452_0107;47_2806\n")
    (row,) = read_metadata(p)
    assert row["Subjects"] == ["452_0107", "47_2806"]
    assert row["TrialName"] == "Sequence12_n02_07072022"


def test_bird_from_csv_header_is_checked(tmp_path):
    seq = small_sequence(n_frames=3)
    d = pop3d.write_sequence(seq, tmp_path / "Sequence7_n02_01072022")  # no metadata: from headers
    for f in (d / "Annotation").glob("*.csv"):
        f.write_text(f.read_text().replace("54_0107", EVIL))
    with pytest.raises(FormatError) as e:
        pop3d.read_sequence(d)
    msg = _one_line(e)
    assert "Keypoint2D.csv, line 1" in msg and "bird name '../../../../x/b'" in msg


def test_writers_refuse_hostile_names(tmp_path):
    from pop3d.io.pipeline_files import write_marker_template

    with pytest.raises(FormatError, match="bird name"):
        pop3d.write_sequence(small_sequence(n_frames=3, birds=("452_0107", EVIL)), tmp_path)
    with pytest.raises(FormatError, match="bird name"):
        write_marker_template(tmp_path / "x.mp", EVIL, {"hd1": [0, 0, 0]})
    assert list(tmp_path.iterdir()) == []


def test_bird_from_metadata_is_checked_by_read_sequence(tmp_path):
    d = pop3d.write_sequence(small_sequence(n_frames=3), tmp_path)
    meta = tmp_path / "Pop3DMetadata.csv"
    meta.write_text(meta.read_text().replace("54_0107", EVIL))
    with pytest.raises(FormatError, match="column 'Subjects'.*path separator"):
        pop3d.read_sequence(d)


def test_vicon_labels_are_checked(tmp_path):
    m = MocapData([f"{EVIL}:bp1", "ok:bp2"], np.zeros((3, 2, 3)), [1, 2, 3])
    p = write_vicon_csv(tmp_path / "t.csv", m)
    with pytest.raises(FormatError) as e:
        read_vicon_csv(p)
    assert "t.csv, line 3, column 3" in _one_line(e) and "mo-cap label" in str(e.value)
    m = MocapData(["a:b:bp1"], np.zeros((3, 1, 3)), [1, 2, 3])
    with pytest.raises(FormatError, match="more than one ':'"):
        read_vicon_csv(write_vicon_csv(tmp_path / "t2.csv", m))
    m = MocapData(["452_0107:bp1", "*12"], np.zeros((3, 2, 3)), [1, 2, 3])  # unlabelled kept
    assert read_vicon_csv(write_vicon_csv(tmp_path / "t3.csv", m)).labels == ["452_0107:bp1", "*12"]


def test_raw_tracking_and_template_names_are_checked(tmp_path):
    p = tmp_path / "Raw3DTrackingData.csv"
    p.write_text(f"Frame,{EVIL}_hd1_x,{EVIL}_hd1_y,{EVIL}_hd1_z\n1,0,0,0\n")
    with pytest.raises(FormatError, match=r"line 1, column '\.\./.*mo-cap label"):
        read_raw_tracking(p)
    q = tmp_path / "b.customFeatures.txt"
    q.write_text(f"{EVIL}_hd_beak=1,2,3\n")
    with pytest.raises(FormatError, match="line 1: keypoint name"):
        read_custom_features(q)


def test_species_names_are_checked(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('name = "x"\n[[bodies]]\nname = "../../b"\nprefix = "hd"\n'
                 'markers = ["hd1", "hd2", "hd3"]\n')
    with pytest.raises(SpeciesError, match="column 'bodies #1.name'.*path separator"):
        read_species(p)
    p.write_text('name = "x"\n[[bodies]]\nname = "head"\nprefix = "hd"\n'
                 'markers = ["hd1", "hd2", "' + "h" * 150 + '"]\n')
    with pytest.raises(SpeciesError, match="longer than 100 bytes"):
        read_species(p)


def test_n6000_bird_and_camera_names_are_checked(tmp_path):
    p = tmp_path / "Train-2D.json"
    p.write_text(json.dumps({"info": {"Keypoints": ["hd_beak"]},
                             "Annotations": [{"Image-ID": 0, "BirdID": [EVIL], "Path": "a.jpg"}]}))
    with pytest.raises(FormatError, match=r"Annotations\[0\]\.BirdID.*bird name"):
        pop3d.read_n6000(p)


def _tree(root):
    return {os.path.relpath(os.path.join(d, f), root) for d, _, fs in os.walk(root) for f in fs}


@pytest.fixture
def synthetic(tmp_path):
    root = tmp_path / "data"
    assert main(["synth", str(root), "--birds", "1", "--seconds", "2", "--resolution", "960x540",
                 "--no-video", "--no-progress", "--seed", "3"]) == 0
    seq = next(root.glob("Pigeon01/Sequence*"))
    assert main(["annotate-sim", str(seq)]) == 0
    return tmp_path, seq


def test_run_on_a_hostile_bird_name_writes_nothing(synthetic, capsys):
    tmp_path, seq = synthetic
    bird = read_metadata(tmp_path / "data" / "Pop3DMetadata.csv")[0]["Subjects"][0]
    meta = tmp_path / "data" / "Pop3DMetadata.csv"
    meta.write_text(meta.read_text().replace(bird, EVIL))
    before = _tree(tmp_path)
    capsys.readouterr()
    assert main(["run", str(seq)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bird name '../../../../x/b'" in err
    assert _tree(tmp_path) == before
    # the same name in the mo-cap file's columns (no metadata row to name the birds)
    meta.write_text(meta.read_text().replace(EVIL, bird))
    raw = seq / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv"
    lines = raw.read_text().split("\n")
    raw.write_text("\n".join([lines[0].replace(bird, EVIL)] + lines[1:]))
    before = _tree(tmp_path)
    assert main(["run", str(seq)]) == 2
    assert "mo-cap label" in capsys.readouterr().err
    assert _tree(tmp_path) == before


def test_import_mocap_templates_refuse_hostile_subject(tmp_path, capsys):
    rng = np.random.default_rng(0)
    labels = [f"{EVIL}:{m}" for m in ("bp1", "bp2", "bp3", "bp4", "hd1", "hd2", "hd3", "hd4")]
    pts = rng.normal(0, 30, (300, 8, 3)) + [0, 0, 200]
    p = write_vicon_csv(tmp_path / "trial.csv", MocapData(labels, pts, np.arange(1, 301)))
    before = _tree(tmp_path)
    rc = main(["import-mocap", str(p), "--out", str(tmp_path / "out" / "Raw3DTrackingData.csv"),
               "--templates", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "trial.csv, line 3" in err
    assert _tree(tmp_path) == before
