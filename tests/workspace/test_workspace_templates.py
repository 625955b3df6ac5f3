"""The workspace owns the keypoint templates: one reader and one writer, fingerprints, one commit (issue 14)."""

import errno
import json
import re
from pathlib import Path

import numpy as np
import pytest

from pop3d.cli import main as cli
from pop3d.errors import EnvironmentProblem, FormatError
from pop3d.pipeline.steps import keypoint_templates, open_context, step_template
from pop3d.workspace import Workspace

POP3D = Path(__file__).resolve().parents[2] / "pop3d"


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """A synthetic session with simulated clicks and solved templates in a separate workspace."""
    from pop3d.synth import synthesize

    root = tmp_path_factory.mktemp("synth_templates")
    seq = synthesize(root, birds=2, seconds=3, seed=11, resolution=(960, 540), video=False, progress=False)
    ws = root / "ws"
    assert cli(["annotate-sim", str(seq), "--workspace", str(ws), "--frames", "5", "--noise-px", "1",
                "--seed", "2"]) == 0
    assert cli(["template", str(seq), "--workspace", str(ws)]) in (0, 4)
    return seq, ws


def test_every_template_file_is_written_and_read_through_the_workspace(solved):
    seq, root = solved
    ctx = open_context(seq, root)
    ws = ctx.ws
    status = ws.read_template_status()
    assert len(status) == len(ctx.seq.birds) * len(ctx.seq.species.keypoint_names)
    for bird in ctx.seq.birds:
        pts, st = ws.read_template(bird, with_status=True)
        doc = ws.read_template_doc(bird)
        placed = {k for k, e in doc["keypoints"].items() if e["status"] != "refused"}
        assert set(pts) == placed and st == {kp: status[(bird, kp)]["status"] for kp in st}
        for k in placed:
            assert np.allclose(pts[k], doc["keypoints"][k]["xyz_mm"])
        ref = ws.custom_features_path(bird)
        assert ref.exists() == bool(placed)
        assert str(ws.template_path(bird)) in ws.reads  # fingerprinted
    timing = ws.read_timing()
    assert set(timing) >= {"model", "offset_mocap_frames"}
    assert keypoint_templates(ctx).keys() == set(ctx.seq.birds)


def test_the_reference_template_is_read_when_there_is_no_native_one(solved, tmp_path):
    seq, root = solved
    ws = Workspace(seq, tmp_path)
    bird = open_context(seq, root).seq.birds[0]
    assert ws.read_template(bird) is None
    ws.write_custom_features(bird, {"hd_beak": [1.0, 2.0, 3.0]})
    pts, st = ws.read_template(bird, with_status=True)
    assert np.allclose(pts["hd_beak"], [1, 2, 3]) and st == {"hd_beak": "good"}
    # another sequence's Data/ folder of the same bird-day
    other = ws.read_template(bird, folder=Path(root) / "Data")
    own = Workspace(seq, root).read_template(bird)
    assert other.keys() == own.keys() and all(np.allclose(other[k], v) for k, v in own.items())
    assert str(Path(root) / "Data" / f"{bird}.template.json") in ws.reads


def test_a_changed_template_is_seen_by_changed_since(solved, tmp_path):
    seq, root = solved
    ws = Workspace(seq, root)
    bird = open_context(seq, root).seq.birds[0]
    ws.read_template_doc(bird)
    fp = dict(ws.reads)
    p = ws.template_path(bird)
    data = p.read_bytes()
    try:
        p.write_bytes(data.replace(b'"version": 2', b'"version": 2 '))
        assert p in ws.changed_since(fp.values())
    finally:
        p.write_bytes(data)


def test_malformed_template_files_name_the_file(solved, tmp_path):
    seq, _ = solved
    ws = Workspace(seq, tmp_path)
    (tmp_path / "Data").mkdir()
    ws.template_path("b1").write_text('{"keypoints": {"hd_beak": {"xyz_mm": [1, 2]}}}')
    with pytest.raises(FormatError, match=r"b1\.template\.json.*3 values"):
        ws.read_template_doc("b1")
    ws.timing_path().write_text('{"model": "auto"}')
    with pytest.raises(FormatError, match=r"timing\.json"):
        ws.read_timing()


def test_the_template_files_are_one_commit(solved, tmp_path):
    from pop3d.atomic import inject_fault

    seq, root = solved
    ctx = open_context(seq, tmp_path)
    for name in (Path(root) / "Data").iterdir():
        if name.name.endswith("annotations.csv"):
            (tmp_path / "Data").mkdir(exist_ok=True)
            (tmp_path / "Data" / name.name).write_bytes(name.read_bytes())
    bird = ctx.seq.birds[0]
    theirs = ctx.ws.write_custom_features(bird, {"hd_beak": [1.0, 2.0, 3.0]}).read_bytes()  # not pop3d's
    step_template(ctx, time_offset="none")
    orig = ctx.ws.custom_features_path(bird).with_name(f"{bird}.customFeatures.txt.orig")
    assert orig.read_bytes() == theirs  # kept before pop3d first overwrote it
    before = {p: p.read_bytes() for p in (tmp_path / "Data").iterdir() if "template" in p.name or
              "customFeatures" in p.name or "timing" in p.name}
    assert len(before) >= 4
    with inject_fault(errno.ENOSPC, after=2), pytest.raises(EnvironmentProblem):
        step_template(ctx, time_offset=1.0)
    assert {p: p.read_bytes() for p in before} == before  # not a mixed set
    assert not list(tmp_path.rglob(".*.tmp"))
    step_template(ctx, time_offset="none")
    assert orig.read_bytes() == theirs  # only the first overwrite keeps a copy


def test_no_pipeline_module_opens_the_template_files_itself():
    """Only pop3d/workspace/ builds template file names (the parsers take a path from it)."""
    pat = re.compile(r"""\}\.(template\.json|template_status\.csv|customFeatures\.txt|timing\.json)["']""")
    offenders = []
    for p in POP3D.rglob("*.py"):
        if p.parent.name == "workspace":
            continue
        code = re.sub(r'"""[\s\S]*?"""', "", p.read_text())  # docstrings may name the files
        code = "\n".join(line for line in code.splitlines() if not line.lstrip().startswith("#"))
        offenders += [f"{p.relative_to(POP3D)}: {m.group(0)}" for m in pat.finditer(code)]
    # export's status path (see docs/architecture.md); the synthetic writer, which writes the published
    # dataset's own reference templates beside its mo-cap (pop3d.synth may not import the workspace,
    # an import contract)
    allowed = {"export/template_status.py", "synth/writer.py"}
    assert [o for o in offenders if o.split(":")[0] not in allowed] == []


def test_workspace_name_is_spelled_once():
    hits = []
    for p in list(POP3D.rglob("*.py")):
        code = re.sub(r'"""[\s\S]*?"""', "", p.read_text())
        for line in code.splitlines():
            if re.search(r"""["']POP3DAP_Data["']""", line) and not line.lstrip().startswith("#"):
                hits.append(f"{p.relative_to(POP3D)}: {line.strip()}")
    assert hits == ['io/layout.py: WORKSPACE_NAME = "POP3DAP_Data"'], hits
    assert json.dumps(Workspace("/x/Sequence1_n01_01072022").root.name) == '"POP3DAP_Data"'
