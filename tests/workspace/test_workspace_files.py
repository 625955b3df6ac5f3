"""Workspace: one reader per result, fingerprints of what was read, provenance, changes seen by a Session."""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pop3d.errors import FormatError
from pop3d.workspace import DEFAULT_NAME, Workspace

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def seq_path(tmp_path_factory):
    from pop3d.synth import synthesize

    root = tmp_path_factory.mktemp("synth")
    return synthesize(root, birds=2, seconds=3, seed=7, resolution=(960, 540), video=False, progress=False)


def test_the_default_workspace_and_its_files(tmp_path):
    ws = Workspace(tmp_path / "Sequence1_n01_01072022")
    assert ws.root == tmp_path / "Sequence1_n01_01072022" / DEFAULT_NAME
    assert ws.verdicts_path.relative_to(ws.root).as_posix() == "QA/verdicts.csv"
    assert ws.propagation_path.name == "Sequence1_n01_01072022.propagation.npz"
    assert ws.journal_path.relative_to(ws.root).as_posix() == "autosave/Sequence1_n01_01072022.journal.jsonl"


def test_reads_are_fingerprinted_and_changed_since_names_what_changed(tmp_path):
    from pop3d.review.verdicts import VerdictStore

    ws = Workspace(root=tmp_path, trial="T")
    store = VerdictStore(["452_0107"])
    assert ws.read_verdicts(store) is False  # no file yet: read as missing
    ws.verdicts_path.parent.mkdir(parents=True)
    ws.verdicts_path.write_text("frame,bird,body_part,verdict\n1,452_0107,,ok\n")
    assert ws.changed_since() == [ws.verdicts_path]  # it appeared
    assert ws.read_verdicts(store) and store.get(1, "452_0107") == ("accept", "")
    fps = list(ws.reads.values())
    assert ws.changed_since(fps) == []
    ws.verdicts_path.write_text("frame,bird,body_part,verdict\n2,452_0107,,ok\n")
    assert ws.changed_since([fp.to_dict() for fp in fps]) == [ws.verdicts_path]


def test_flags_have_one_reader_and_one_rule_for_frames(tmp_path, seq_path):
    from pop3d.io.dataset import read_sequence

    seq = read_sequence(seq_path)
    ws = Workspace(seq_path, tmp_path)
    ws.flags_path.parent.mkdir(parents=True)
    ws.flags_path.write_text(f"frame,bird,body_part,reason,score\n2,{seq.birds[0]},hd,gesd,3.5\n7,,,gap,\n")
    fl = ws.read_flags(seq.birds, seq.species, seq.n_frames)
    assert fl.frame.tolist() == [2, 7] and fl.bird.tolist() == [0, -1] and fl.frame_mask(seq.n_frames).sum() == 2
    ws.flags_path.write_text(f"frame,bird,body_part,reason,score\n{seq.n_frames},{seq.birds[0]},hd,gesd,1\n")
    with pytest.raises(FormatError, match=r"flags.csv, line 2, column 'frame'.*outside"):
        ws.read_flags(seq.birds, seq.species, seq.n_frames)
    from pop3d.export.loading import load_source

    with pytest.raises(FormatError, match=r"flags.csv, line 2, column 'frame'"):
        load_source(seq_path, workspace=tmp_path)  # export: the same reader, the same refusal


def test_cli_qa_uses_predictions_and_records_its_inputs(tmp_path, seq_path):
    from pop3d.cli import main as cli

    assert cli(["qa", str(seq_path), "--workspace", str(tmp_path), "--no-plots", "--json"]) == 0
    report = Workspace(seq_path, tmp_path).read_qa_report()
    prov = report["provenance"]
    inputs = {Path(fp["path"]).name for fp in prov["inputs"]}
    assert prov["version"] and prov["parameters"]["alpha"] == 0.05
    assert any(n.endswith("-Extrinsics.p") for n in inputs) and "Raw3DTrackingData.csv" in inputs
    assert all(fp["sha256"] for fp in prov["inputs"])
    pred = seq_path / "Predictions"
    if pred.is_dir():  # a synthetic session ships detector predictions: `pop3d qa SEQ` uses them
        assert report["predictions"] == str(pred)
        assert "detector_3d" in report and report["gesd_filter"]["units"] >= 0   # both detector views ran


_CLI = "import sys; sys.path.insert(0, %r); from pop3d.cli import main; sys.exit(main(sys.argv[1:]))"


def test_a_change_made_by_the_cli_is_visible_to_an_open_session_within_2_s(tmp_path, seq_path):
    from pop3d.state.session import Session

    session = Session.open(seq_path, workspace=tmp_path, predictions=False)
    assert len(session.flags) == 0 and session.poll_workspace() == []
    redraws = []
    session.data_changed.connect(lambda: redraws.append(1))
    r = subprocess.run([sys.executable, "-c", _CLI % str(REPO), "qa", str(seq_path), "--workspace", str(tmp_path),
                        "--no-plots"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0 and not session.poll_workspace():
        time.sleep(0.05)
    seen = time.monotonic() - t0
    flags = Workspace(seq_path, tmp_path).read_flags(session.birds, session.species, session.n_frames)
    assert seen < 2.0 and len(session.flags) == len(flags) > 0 and redraws
    assert np.array_equal(session.flags.frame, flags.frame)
    assert session.poll_workspace() == []  # seen once


def test_session_reloads_propagation_written_by_another_process(tmp_path, seq_path):
    from pop3d.io.dataset import read_sequence
    from pop3d.pipeline.propagate import Propagation
    from pop3d.state.session import Session

    session = Session.open(seq_path, workspace=tmp_path, predictions=False)
    seq = read_sequence(seq_path)
    frames = np.arange(seq.n_frames)
    p2 = seq.points2d + 1.5
    prop = Propagation(list(seq.birds), list(seq.point_names), frames, seq.points3d + 2.0, p2,
                       np.isfinite(p2).all(-1), seq.bbox)
    ws = Workspace(seq_path, tmp_path)
    ws.write_propagation(prop, seq.camera_names, ws.provenance("propagate", {}, inputs=[]))
    assert [p.name for p in session.poll_workspace()] == [ws.propagation_path.name]
    assert np.allclose(session.points3d, seq.points3d + 2.0, equal_nan=True)
    meta = json.loads(str(np.load(ws.propagation_path)["provenance"]))
    assert meta["step"] == "propagate"


def test_qa_outputs_are_one_commit_a_failure_leaves_the_previous_set(tmp_path, seq_path):
    import errno

    from pop3d.atomic import inject_fault
    from pop3d.errors import EnvironmentProblem
    from pop3d.qa.step import step_qa

    first = step_qa(seq_path, workspace=tmp_path, plots=False)
    before = {p: Path(p).read_bytes() for p in first.files.values()}
    with inject_fault(errno.ENOSPC, after=2), pytest.raises(EnvironmentProblem, match="disk is full"):
        step_qa(seq_path, workspace=tmp_path, plots=False, points="published", cfg=None, predictions=None)
    assert {p: Path(p).read_bytes() for p in first.files.values()} == before  # not a mixed set
    assert not list(tmp_path.rglob(".*.tmp"))


def test_writers_never_leave_the_workspace(tmp_path):
    import os

    from pop3d.errors import Pop3dError
    from pop3d.review.verdicts import VerdictStore

    outside = tmp_path / "outside"
    outside.mkdir()
    root = tmp_path / "ws"
    root.mkdir()
    os.symlink(outside, root / "QA")  # a link out of the workspace
    with pytest.raises(Pop3dError, match="refusing to write outside"):
        Workspace(root=root, trial="T").write_verdicts(VerdictStore(["452_0107"]))
    assert not list(outside.iterdir())
    with pytest.raises(FormatError, match="sequence name"):
        Workspace(root=root, trial="../../x")
    with pytest.raises(FormatError, match="bird name '../evil'"):
        Workspace(root=root, trial="T").template_path("../evil")


def test_pipeline_outputs_record_their_inputs_parameters_and_version(tmp_path, seq_path):
    from pop3d import __version__
    from pop3d.cli import main as cli
    from pop3d.io.dataset import read_sequence

    ws = Workspace(seq_path, tmp_path)
    assert cli(["annotate-sim", str(seq_path), "--workspace", str(tmp_path), "--frames", "8", "--noise-px", "1", "--seed", "1"]) == 0
    assert cli(["run", str(seq_path), "--workspace", str(tmp_path)]) == 0
    prov = json.loads(str(np.load(ws.propagation_path)["provenance"]))
    names = {Path(fp["path"]).name for fp in prov["inputs"]}
    bird = read_sequence(seq_path).birds[0]
    assert prov["version"] == __version__ and prov["parameters"]["clamp"] is False
    assert {f"{bird}.template.json", f"{bird}.mp", "Raw3DTrackingData.csv"} <= names
    assert any(n.endswith("-SyncArray.p") for n in names) and any(n.endswith("-Intrinsics.p") for n in names)
    template = json.loads((tmp_path / "Data" / f"{bird}.template.json").read_text())
    tprov = template.get("provenance", template)
    assert ws.annotations_path.name in {Path(fp["path"]).name for fp in tprov["inputs"]}
