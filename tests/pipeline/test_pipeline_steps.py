"""End to end on a small synthetic session (4K, no video): annotate-sim, run, validate, bad input."""

import hashlib
import json
import shutil

import numpy as np
import pytest

from pop3d.cli import main as cli
from pop3d.io.dataset import read_sequence
from pop3d.pipeline.poses import video_to_mocap
from pop3d.pipeline.steps import load_annotations, open_context, read_timing


def _digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from pop3d.synth import synthesize

    root = tmp_path_factory.mktemp("synth")
    seq = synthesize(root, birds=2, seconds=10, seed=11, video=False, progress=False)
    published = _digest(seq / "Annotation")
    assert cli(["annotate-sim", str(seq), "--frames", "8", "--noise-px", "2", "--seed", "3"]) == 0
    assert cli(["run", str(seq)]) == 0
    return seq, published


def test_run_writes_published_layout_in_workspace(session):
    seq, published = session
    trial = seq.name
    for cam in ("Cam1", "Cam2", "Cam3", "Cam4"):
        for kind in ("Keypoint2D", "Keypoint3D", "BBox"):
            p = seq / "POP3DAP_Data" / "Annotation" / f"{trial}-{cam}-{kind}.csv"
            assert p.exists(), p
    head = (seq / "POP3DAP_Data" / "Annotation" / f"{trial}-Cam1-Keypoint2D.csv").read_text().split("\n", 1)[0]
    assert head.startswith(",frame,") and head.endswith("_hd_rightEye_y")
    assert _digest(seq / "Annotation") == published  # the published files are untouched
    assert (seq / "POP3DAP_Data" / "Data" / f"{trial}.poses.npz").exists()


def test_validate_meets_targets(session, capsys):
    seq, _ = session
    capsys.readouterr()
    assert cli(["validate", str(seq), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    t, p = res["template"], res["propagation"]
    assert t["rmse_mm_good"] <= 2.0, t  # keypoints within the good level (docs/pipeline.md)
    assert t["error_mm_max"] <= 10.0, t  # uncertain ones are placed too, within twice the paper's 5 mm
    assert p["rmse_2d_px_clean"] <= 2.0 and p["rmse_3d_mm_clean"] <= 3.0, p
    assert res["poses"]["worst_ratio"] <= 1.2


def test_time_offset_is_estimated(session):
    seq, _ = session
    ctx = open_context(seq)
    timing = read_timing(ctx)
    with np.load(seq / "GroundTruth" / "poses.npz") as z:
        true = z["mocap_frames"][0] + (z["video_times"] - z["mocap_times"][0]) * 100.0
    frames = np.arange(len(true))
    est = video_to_mocap(ctx.seq.sync[0], frames, timing["model"], timing["offset_mocap_frames"])
    raw = video_to_mocap(ctx.seq.sync[0], frames, "piecewise", 0.0)
    assert np.nanmean(np.abs(est - true)) < 0.6 < np.nanmean(np.abs(raw - true))


def test_each_step_on_its_own_with_json(session, capsys):
    seq, _ = session
    capsys.readouterr()
    assert cli(["triangulate", str(seq), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["triangulated"] > 0 and out["residual_px_median"] < 3.0
    assert cli(["propagate", str(seq), "--json", "--no-csv", "--clamp"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == read_sequence(seq, tables="none").n_frames and out["cameras"] == 4 and out["files"][-1].endswith(".propagation.npz")


def test_store_reads_native_clicks(session):
    seq, _ = session
    store = load_annotations(open_context(seq))
    assert len(store.frames()) == 8 and len(store) > 0


def test_missing_annotations_is_a_clear_error(tmp_path, session, capsys):
    seq, _ = session
    ws = tmp_path / "ws"
    capsys.readouterr()
    assert cli(["template", str(seq), "--workspace", str(ws)]) == 2
    err = capsys.readouterr().err
    assert "no manual annotations" in err and "annotate-sim" in err and "Traceback" not in err


def test_unknown_bird_in_clicks_is_named(tmp_path, session, capsys):
    seq, _ = session
    ws = tmp_path / "ws"
    (ws / "Data").mkdir(parents=True)
    (ws / "Data" / f"{seq.name}.annotations.csv").write_text(
        "camera,frame,bird,keypoint,x,y,state\nCam1,10,999_0101,hd_beak,1,2,clicked\n")
    assert cli(["triangulate", str(seq), "--workspace", str(ws)]) == 2
    err = capsys.readouterr().err
    assert "line 2" in err and "999_0101" in err


def test_annotate_sim_without_birds_or_with_a_wrong_visibility_is_named(tmp_path, session, capsys):
    """A sequence copied without its metadata row and tables knows no birds; a visibility.npz of another
    sequence does not fit the ground truth: each a one-line error naming it (exit 2), not an IndexError."""
    import shutil

    seq, _ = session
    bare = tmp_path / "Pigeon02" / seq.name
    shutil.copytree(seq, bare, ignore=shutil.ignore_patterns("Annotation"))
    capsys.readouterr()
    assert cli(["annotate-sim", str(bare), "--workspace", str(tmp_path / "ws")]) == 2
    assert "no birds known" in capsys.readouterr().err
    wrong = tmp_path / "wrong" / seq.parent.name / seq.name
    shutil.copytree(seq.parent.parent, wrong.parent.parent)
    vis = wrong / "GroundTruth" / "visibility.npz"
    with np.load(vis) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["visibility"] = arrays["visibility"][:, :, :1]  # one bird of two
    np.savez(vis, **arrays)
    assert cli(["annotate-sim", str(wrong), "--workspace", str(tmp_path / "ws2")]) == 2
    err = capsys.readouterr().err
    assert "visibility.npz" in err and "visibility has shape" in err and "Traceback" not in err


def test_propagate_without_template_is_a_clear_error(tmp_path, session, capsys):
    seq, _ = session
    capsys.readouterr()
    assert cli(["propagate", str(seq), "--templates", str(tmp_path)]) == 2
    assert "no keypoint template for bird" in capsys.readouterr().err


def test_help_of_every_command(capsys):
    for cmd in ("poses", "triangulate", "template", "propagate", "run", "validate", "annotate-sim"):
        with pytest.raises(SystemExit) as e:
            cli([cmd, "--help"])
        assert e.value.code == 0
        assert "--json" in capsys.readouterr().out


def test_templates_reused_from_another_workspace(tmp_path, session, capsys):
    seq, _ = session
    ws2 = tmp_path / "ws2"
    capsys.readouterr()
    assert cli(["propagate", str(seq), "--workspace", str(ws2), "--no-csv", "--json",
                "--templates", str(seq / "POP3DAP_Data" / "Data")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["files"][0].startswith(str(ws2))
    a = np.load(out["files"][0])["points3d"]
    b = np.load(seq / "POP3DAP_Data" / "Annotation" / f"{seq.name}.propagation.npz")["points3d"]
    # same templates, but ws2 has no timing file (offset 0): close, not identical
    assert np.nanmedian(np.abs(a - b)) < 5.0


def test_template_without_the_body_plan_prior(tmp_path, session, capsys):
    """``--no-body-prior``: every keypoint from its own bird's clicks; the side file has no prior, and the default
    run (the synthetic birds share a body plan) did use it."""
    seq, _ = session
    ws = tmp_path / "ws"
    shutil.copytree(seq / "POP3DAP_Data" / "Data", ws / "Data")
    for f in (ws / "Data").glob("*.template.json"):
        f.unlink()
    assert cli(["template", str(seq), "--workspace", str(ws), "--no-body-prior"]) == 0
    bird = read_sequence(seq, tables="none").birds[0]
    off = json.loads((ws / "Data" / f"{bird}.template.json").read_text())
    on = json.loads((seq / "POP3DAP_Data" / "Data" / f"{bird}.template.json").read_text())
    assert "body_prior" not in off and not any("prior" in (k or {}) for k in off["keypoints"].values())
    assert on["body_prior"]["kappa_across"] < 0.25 and any("prior" in (k or {}) for k in on["keypoints"].values())
