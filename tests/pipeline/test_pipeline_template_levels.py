"""Template levels (good / uncertain / refused), the status outputs and exit 4 on empty results.

The session is issue 12's: ``synth --birds 2 --seconds 4 --seed 31 --resolution 960x540
--no-video``, ``annotate-sim --frames 5 --noise-px 1 --seed 3``; with the earlier fixed
3 mm refusal it placed 0 of 18 keypoints and exited 0.
"""

import csv
import json
import re

import numpy as np
import pytest

from pop3d.errors import FormatError, Pop3dError
from pop3d.pipeline.template import (
    CHI2_3_90, STATUS_COLUMNS, TemplateLevels, read_template_json, read_template_status)
from cli_runner import run_in_process as _cli


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    root = tmp_path_factory.mktemp("levels")
    assert _cli("synth", root, "--birds", 2, "--seconds", 4, "--seed", 31, "--resolution", "960x540",
                "--no-video")[0] == 0
    seq = next(root.glob("*/Sequence*"))
    assert _cli("annotate-sim", seq, "--frames", 5, "--noise-px", 1, "--seed", 3)[0] == 0
    rc, out, err = _cli("run", seq, "--json")
    assert rc == 0, err
    return seq, json.loads(out)


def test_levels_follow_the_error_budget():
    lv = TemplateLevels()
    r90 = np.sqrt(CHI2_3_90 / 3.0)
    assert lv.good_mm == pytest.approx(5.0 / r90) and lv.refuse_mm == pytest.approx(10.0 / r90)
    assert lv.good_mm == pytest.approx(3.4637, abs=1e-4)
    assert TemplateLevels.from_budget(4.0).refuse_mm == pytest.approx(8.0 / r90)
    with pytest.raises(Pop3dError):
        TemplateLevels(5.0, 4.0)


def test_status_follows_the_levels(session):
    seq, summary = session
    data = seq / "POP3DAP_Data" / "Data"
    with (data / f"{seq.name}.template_status.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == STATUS_COLUMNS == ("bird", "keypoint", "status", "uncertainty_mm", "n_views", "reason")
    lv = TemplateLevels()
    status = read_template_status(data / f"{seq.name}.template_status.csv")
    assert len(status) == 18
    for (bird, kp), st in status.items():
        u = st["uncertainty_mm"]
        assert st["reason"]
        if st["status"] == "good":
            assert u <= lv.good_mm
        elif st["status"] == "uncertain":
            assert lv.good_mm < u <= lv.refuse_mm
        else:  # too vague (u or the tail beyond 2 E), or too few views / not clicked
            assert not (u <= lv.refuse_mm) or st["n_views"] < 2 or st["reason"].startswith("P(error > 10 mm)")
        assert summary["template"]["per_bird"][bird]["keypoints"][kp]["status"] == st["status"]
    for bird in summary["template"]["per_bird"]:
        pts, sts = read_template_json(data / f"{bird}.template.json", with_status=True)
        assert set(pts) == {k for k, s in sts.items() if s != "refused"}
        assert sts == {kp: v["status"] for (b, kp), v in status.items() if b == bird}


def test_issue_12_session_is_placed_and_accurate(session):
    seq, summary = session
    gt = json.loads((seq / "GroundTruth" / "templates.json").read_text())
    clicks = {}
    for row in csv.DictReader((seq / "POP3DAP_Data" / "Data" / f"{seq.name}.annotations.csv").open()):
        if row["state"] == "clicked":
            clicks[(row["bird"], row["keypoint"])] = clicks.get((row["bird"], row["keypoint"]), 0) + 1
    eligible = [k for k, n in clicks.items() if n >= 2]
    err = []
    for bird, kp in eligible:
        e = summary["template"]["per_bird"][bird]["keypoints"][kp]
        if e["status"] != "refused":
            xyz = read_template_json(seq / "POP3DAP_Data" / "Data" / f"{bird}.template.json")[kp]
            err.append(np.linalg.norm(xyz - gt[bird]["bodies"][kp.split("_")[0]][kp]))
    # the >= 90% target is over 20 sessions (benchmarks/bench_template_levels.py, ~90-91%); one
    # session varies around it (this one: 14 of 16 with the two-view tail rule)
    assert len(err) >= 0.85 * len(eligible)
    assert np.median(err) <= 5.0 and max(err) <= 10.0
    for bird in summary["template"]["per_bird"]:
        doc = json.loads((seq / "POP3DAP_Data" / "Data" / f"{bird}.template.json").read_text())
        assert doc["levels"]["beyond_mm"] == 10.0
        for kp, e in doc["keypoints"].items():
            if e["status"] != "refused":
                assert e["p_beyond"] <= 0.05, (bird, kp)


def test_nothing_placed_exits_4_with_the_reason(session, tmp_path):
    seq, _ = session
    ws = tmp_path / "ws"
    (ws / "Data").mkdir(parents=True)
    (ws / "Data" / f"{seq.name}.annotations.csv").write_bytes(
        (seq / "POP3DAP_Data" / "Data" / f"{seq.name}.annotations.csv").read_bytes())
    rc, out, err = _cli("run", seq, "--workspace", ws, "--max-uncertainty", 0.5)
    assert rc == 4
    assert err.count("\n") == 1 and "no keypoint placed" in err and "refuse level 0.50 mm" in err
    assert "template: 0/18 keypoints placed" in out and "propagate" not in out  # run stopped before propagating
    assert not (ws / "Annotation" / f"{seq.name}.propagation.npz").exists()
    rc, out, err = _cli("propagate", seq, "--workspace", ws)
    assert rc == 4 and "no finite keypoint" in err


def test_a_bird_nobody_annotated_is_reported_not_a_failure(session, tmp_path):
    seq, summary = session
    bird0, bird1 = list(summary["template"]["per_bird"])
    src = (seq / "POP3DAP_Data" / "Data" / f"{seq.name}.annotations.csv").read_text().splitlines(keepends=True)
    ws = tmp_path / "ws"
    (ws / "Data").mkdir(parents=True)
    (ws / "Data" / f"{seq.name}.annotations.csv").write_text(
        "".join([src[0]] + [r for r in src[1:] if f",{bird1}," not in r]))
    rc, out, err = _cli("run", seq, "--workspace", ws)
    assert rc == 0, err
    assert f"{bird1}: not annotated (9 keypoints not clicked)" in out
    m = re.search(rf"{bird0}: (\d+) placed", out)
    assert m and int(m.group(1)) > 0


def test_status_file_reader_names_the_line(tmp_path):
    p = tmp_path / "T.template_status.csv"
    p.write_text(",".join(STATUS_COLUMNS) + "\nb,hd_beak,maybe,1.0,3,x\n")
    with pytest.raises(FormatError, match="line 2"):
        read_template_status(p)
    p.write_text("bird,keypoint\n")
    with pytest.raises(FormatError, match="line 1"):
        read_template_status(p)
