"""``pop3d species set|show``: a sequence's body plan, checked against its mo-cap and tables (issue 20)."""

import errno
import json
import shutil

import pytest

from pop3d.io.calibration import SIDECAR, read_sidecar
from pop3d.io.dataset import read_sequence
from pop3d.io.layout import workspace_dir
from cli_runner import run_in_process as _cli


@pytest.fixture(scope="module")
def songbird_seq(tmp_path_factory):
    """A songbird session (2 bodies x 3 markers) whose plan was never set: it reads as a pigeon."""
    from pop3d._paths import resource_path

    root = tmp_path_factory.mktemp("song")
    assert _cli("synth", root, "--birds", 2, "--seconds", 3, "--seed", 5, "--resolution", "960x540",
                "--no-video", "--no-progress", "--species", resource_path("species", "songbird.toml"))[0] == 0
    return next(root.glob("*/Sequence*"))


def _unset(seq):
    side = read_sidecar(seq)
    side.pop("species_file", None)
    seq.joinpath(*SIDECAR).write_text(json.dumps(side))
    (workspace_dir(seq) / "species.toml").unlink(missing_ok=True)


def test_set_makes_the_plan_the_sequences_and_the_pipeline_follows_it(songbird_seq, tmp_path):
    seq = tmp_path / songbird_seq.name
    shutil.copytree(songbird_seq, seq)
    _unset(seq)
    rc, out, _ = _cli("species", "show", seq, "--json")
    shown = json.loads(out)
    assert rc == 0 and shown["name"] == "pigeon" and shown["mocap"]["ok"] is False
    assert "bp4" in shown["mocap"]["error"]  # the pigeon's fourth backpack marker is not in this mo-cap
    rc, out, err = _cli("species", "set", seq, "songbird", "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["species"] == "songbird" and res["mocap"]["birds"] and res["mocap"]["raw_labels"]
    sq = read_sequence(seq)
    assert sq.species.name == "songbird" and len(sq.species.keypoints) == 7
    assert read_sidecar(seq)["species_file"] == "species.toml"
    rc, out, _ = _cli("species", "show", seq)
    assert rc == 0 and "species songbird: 2 rigid bodies, 7 keypoints" in out and "every marker" in out
    assert _cli("annotate-sim", seq, "--frames", 5, "--noise-px", 0.5, "--seed", 1)[0] == 0
    rc, out, err = _cli("run", seq, "--json")
    assert rc == 0, err
    assert set(json.loads(out)["template"]["per_bird"][sq.birds[0]]["keypoints"]) == set(sq.species.keypoint_names)


def test_a_plan_whose_markers_the_mocap_lacks_is_refused_and_nothing_written(songbird_seq):
    before = (workspace_dir(songbird_seq) / "species.toml").read_bytes(), songbird_seq.joinpath(*SIDECAR).read_bytes()
    rc, out, err = _cli("species", "set", songbird_seq, "one-body")
    assert rc == 2 and err.count("\n") == 1
    assert "body 'torso' (tr)" in err and ".mp" in err  # names the bird's marker template and the body
    assert ((workspace_dir(songbird_seq) / "species.toml").read_bytes(),
            songbird_seq.joinpath(*SIDECAR).read_bytes()) == before


def test_a_plan_the_published_tables_do_not_follow_is_refused(songbird_seq, tmp_path):
    rc, _, err = _cli("species", "set", songbird_seq, "pigeon")  # 4 markers a body: not in this mo-cap
    assert rc == 2 and "bp4" in err
    assert read_sequence(songbird_seq).species.name == "songbird"
    # the songbird's markers are a subset of the pigeon's: a pigeon session's mo-cap fits, its tables do not
    assert _cli("synth", tmp_path, "--birds", 1, "--seconds", 2, "--seed", 2, "--resolution", "960x540",
                "--no-video", "--no-progress")[0] == 0
    pigeon = next(tmp_path.glob("*/Sequence*"))
    rc, _, err = _cli("species", "set", pigeon, "songbird")
    assert rc == 2 and "do not follow plan 'songbird'" in err and "Keypoint2D.csv" in err
    assert read_sequence(pigeon).species.name == "pigeon"


def test_unknown_plan_names_the_shipped_ones_and_bad_files_name_the_field(songbird_seq, tmp_path):
    rc, _, err = _cli("species", "set", songbird_seq, "dodo")
    assert rc == 2 and "shipped: one-body, pigeon, songbird" in err
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[bodies]]\nname = "b"\nprefix = "b"\nmarkers = ["b1", "b2"]\n')
    rc, _, err = _cli("species", "show", bad)
    assert rc == 2 and "bad.toml" in err


def test_set_is_one_commit(songbird_seq, tmp_path):
    from pop3d.atomic import inject_fault

    seq = tmp_path / songbird_seq.name
    shutil.copytree(songbird_seq, seq)
    _unset(seq)
    side = seq.joinpath(*SIDECAR).read_bytes()
    with inject_fault(errno.ENOSPC, after=1):
        rc, _, err = _cli("species", "set", seq, "songbird")
    assert rc == 3 and "disk is full" in err
    assert seq.joinpath(*SIDECAR).read_bytes() == side and not (workspace_dir(seq) / "species.toml").exists()
    assert read_sequence(seq).species.name == "pigeon"
