"""QA on a small synthetic session (no video): accuracy targets, outputs, CLI."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest

from pop3d.cli import main
from pop3d.io.dataset import read_sequence
from pop3d.io.metadata import find_sequences
from pop3d.qa.accuracy import flag_accuracy, true_points3d
from pop3d.qa.gapfill_eval import evaluate_gapfill
from pop3d.qa.mocapqa import load_mocap_quality
from pop3d.qa.predictions import load_predictions
from pop3d.qa.report import run_qa


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from pop3d.synth import synthesize

    root = tmp_path_factory.mktemp("qa_synth")
    synthesize(root, birds=2, seconds=40, seed=4, video=False, progress=False)
    path = find_sequences(root)[0]
    seq = read_sequence(path)
    pred = load_predictions(path / "Predictions", seq.camera_names, seq.birds,
                            seq.species.keypoint_names, seq.n_frames)
    return path, seq, pred


@pytest.fixture(scope="module")
def qa(session):
    _, seq, pred = session
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return run_qa(seq, pred, load_mocap_quality(seq))


def test_flag_accuracy_targets(session, qa):
    _, seq, _ = session
    acc = flag_accuracy(seq, qa.flags, filter_flags=qa.filter_flags)
    assert acc["n_corrupted"] >= 20
    free, comb, det = acc["detector_free"], acc["combined"], acc["detector"]
    assert free["recall_corrupted"] >= 0.95 and free["precision_faulty"] >= 0.90
    assert comb["recall_corrupted"] >= 0.95 and comb["precision_wrong"] >= 0.95
    # on the published points the detector sees the larger corruptions and the sync errors;
    # what it flags is wrong (> 10 mm from the truth)
    assert det["recall_corrupted"] >= 0.2 and det["precision_wrong"] >= 0.95
    assert acc["gesd_filter"]["flagged"] > 0 and set(qa.filter_flags["reason"]) == {"detector"}
    assert not set(qa.flags["reason"]) & {"detector", "detector_consensus"}


def test_gapfill_targets(session):
    _, seq, pred = session
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ev = evaluate_gapfill(seq.points3d, seq.species, pred, seq.cameras, seed=0,
                              reference=true_points3d(seq))
    lin, spl, hyb = ev.mean_rmse
    assert 0.22 <= ev.removed_fraction <= 0.28
    assert hyb <= 6.0 and lin >= 5 * hyb
    assert (ev.coverage[:, 2] == 1).all()
    assert "mean" in ev.table() and set(ev.as_dict()["mean_rmse_mm"]) == {"linear", "spline", "hybrid"}


def test_cli_qa_writes_flags_and_keeps_verdicts(session, capsys):
    path, seq, _ = session
    verdicts = path / "POP3DAP_Data" / "QA" / "verdicts.csv"
    verdicts.parent.mkdir(parents=True, exist_ok=True)
    verdicts.write_text("frame,bird,body_part,verdict\n3,x,bp,ok\n")
    before = verdicts.read_bytes()
    assert main(["qa", str(path), "--predictions", str(path / "Predictions"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    flags = pd.read_csv(path / "POP3DAP_Data" / "QA" / "flags.csv", dtype={"bird": str})
    assert list(flags.columns) == ["frame", "bird", "body_part", "reason", "score"]
    assert set(flags["body_part"]) <= {"bp", "hd"} and set(flags["bird"]) <= set(seq.birds)
    assert {"detector_3d", "residual", "gap"} <= set(flags["reason"])
    assert not flags.duplicated(["frame", "bird", "body_part", "reason"]).any()
    assert out["flags_by_reason"]["residual"] == int((flags["reason"] == "residual").sum())
    assert verdicts.read_bytes() == before
    qa_dir = path / "POP3DAP_Data" / "QA"
    gesd = pd.read_csv(qa_dir / "gesd_filter.csv", dtype={"bird": str})
    assert list(gesd.columns) == list(flags.columns) and set(gesd["reason"]) <= {"detector"}

    def no_nan(name):
        raise AssertionError(f"qa_report.json holds a bare {name}")

    report = json.loads((qa_dir / "qa_report.json").read_text(), parse_constant=no_nan)
    inputs = {p["path"] for p in report["provenance"]["inputs"]}
    assert any("Predictions" in p for p in inputs) and any(p.endswith("Raw3DTrackingData.csv") for p in inputs)
    assert any(p.endswith("-Keypoint3D.csv") for p in inputs) and all("sha256" in p for p in
                                                                    report["provenance"]["inputs"])
    assert report["flags_meaning"].startswith("a flag in flags.csv says")
    for name in ("qa_report.json", "qa_flags.png", "qa_errors.png", "qa_gaps.png",
                 f"{seq.name}-Cam1-Keypoint2DFiltered.csv"):
        assert (qa_dir / name).exists(), name
    filt = read_sequence(path).points2d                           # unchanged published 2D
    assert np.array_equal(np.isnan(filt), np.isnan(seq.points2d))


def test_cli_gaps_posevar_gapfill(session, capsys):
    path, seq, _ = session
    assert main(["gaps", str(path), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    total = [r for r in rows if r["bird"] == "overall" and r["body"] == "all"][0]
    assert total["gaps_1"] + total["gaps_2-30"] + total["gaps_>30"] > 0
    assert main(["pose-variation", str(path), "--json"]) == 0
    pv = json.loads(capsys.readouterr().out)["planes"]
    assert pv["head"]["unique_orientations"] > 50 and pv["body"]["n_valid"] > 0
    assert main(["gapfill-eval", str(path), "--json", "--reference-gaps"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert set(ev["methods"]) == {"linear", "spline"}             # no predictions: no hybrid
    assert main(["gaps", str(path)]) == 0 and "2-30" in capsys.readouterr().out


def test_cli_bad_input_is_one_line(session, tmp_path, capsys):
    path, _, _ = session
    assert main(["qa", str(path), "--predictions", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "predictions not found" in err and "Traceback" not in err
    (tmp_path / "p-Cam1.csv").write_text("scorer,a\nbodyparts,x\ncoords,x\n0,1\n")
    assert main(["qa", str(path), "--predictions", str(tmp_path / "p-Cam1.csv")]) == 2
    err = capsys.readouterr().err
    assert "single-animal file" in err and "mapping file" in err and "Traceback" not in err
