"""``pop3d assemble``: a recording's raw materials (``pop3d synth --raw``) -> a sequence, checked against the truth."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pop3d.assemble import parse_led_box
from pop3d.assemble.inputs import read_clicks
from pop3d.errors import FormatError, Pop3dError
from pop3d.io.calibration import read_sidecar
from pop3d.io.dataset import read_sequence
from pop3d.io.pipeline_files import raw_tracking_path, read_raw_tracking
from pop3d.pickles import load_pickle
from pop3d.synth.raw import _cameras
from cli_runner import run_command as _cli

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 10 s, 1-bird, 640x360 session with its raw materials, assembled once."""
    work = tmp_path_factory.mktemp("assemble")
    r = _cli("synth", work / "ds", "--birds", "1", "--seconds", "10", "--seed", "58", "--resolution", "640x360",
             "--raw", "--no-progress", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    seq, raw = Path(s["sequence"]), Path(s["raw"])
    r = _cli("assemble", raw, "--out", work / "built", "--json")
    assert r.returncode == 0, r.stderr
    return seq, raw, json.loads(r.stdout), work


def test_writes_a_readable_sequence(recording):
    seq, raw, summary, work = recording
    built = Path(summary["sequence"])
    assert built.name == seq.name and built.parent.name == seq.parent.name
    got = read_sequence(built)
    assert [c.name for c in got.cameras] == ["Cam1", "Cam2", "Cam3", "Cam4"]
    assert got.birds == read_sequence(seq).birds and got.metadata["Subjects"] == got.birds
    assert all(s is not None for s in got.sync) and all(p.exists() for p in got.video_paths)
    mocap = read_raw_tracking(raw_tracking_path(built))
    assert [lab for lab in mocap.labels if lab.startswith("SyncBox_")]  # the sync object is kept
    for b in got.birds:
        assert (raw_tracking_path(built).parent / f"{b}.mp").exists()
    side = read_sidecar(built)
    assert side["species_file"] == "species.toml" and side["image_size"]["Cam1"] == [640, 360]
    steps = {(s["step"], s["camera"]) for s in side["assembly"]}
    assert ("mocap", None) in steps and ("sync", "Cam4") in steps and ("extrinsics", "Cam2") in steps
    assert not list(work.rglob(".pop3d-assemble-*")) and not list(work.rglob("*.tmp"))


def test_close_to_the_truth(recording):
    seq, raw, summary, work = recording
    truth = json.loads((seq / "GroundTruth" / "truth.json").read_text())
    clocks = truth["clocks"]
    built = read_sequence(Path(summary["sequence"]))
    for cam, true in zip(built.cameras, _cameras(truth)):
        assert abs(cam.K[0, 0] / true.K[0, 0] - 1) < 0.003, cam.name  # 640x360 (1280x720: < 0.05 %, bench)
        assert np.hypot(*(cam.K[:2, 2] - true.K[:2, 2])) < 2.0, cam.name
        # 30 clicks with 1 px noise on one bird at 640x360 fix the pose only loosely (issue 21's goal of
        # 4 mm is not reached yet: see docs/calibration.md); a wrong sync or marker would be metres off
        err = np.linalg.norm(cam.center - true.center)
        rep = next(r for r in summary["steps"] if r["step"] == "extrinsics" and r["camera"] == cam.name)
        assert err < 4 * rep["centre_sd_mm"] + 10.0, (cam.name, err, rep["centre_sd_mm"])  # the reported uncertainty is honest
        if err > 30.0:  # a pose this far off is flagged
            assert any("poorly determined" in w for w in rep["warnings"]), (cam.name, err)
        v, m = load_pickle(Path(summary["sequence"]) / "CalibrationInfo" / f"{built.name}-{cam.name}-SyncArray.p")
        true_m = clocks["mocap_first_frame"] + (clocks["video_t0"] + v / clocks["video_rate_true"]) * clocks["mocap_rate"]
        # a video that samples the LED instantly times each flash to +-17 ms (docs/calibration.md)
        assert np.abs(m - true_m).max() / clocks["mocap_rate"] * 1e3 < 20.0, cam.name  # ms
        # the pairs span the whole video (its last flash is cut by its end), each on the fitted map
        n_video = clocks["n_video"]
        assert v[0] <= 3 and v[-1] >= n_video - 4, (cam.name, v.tolist(), n_video)
        assert np.all(np.abs(m - (srep_of(summary, cam.name)["map_a"] + srep_of(summary, cam.name)["map_b"] * v))
                      <= 0.5 + 1e-9), cam.name
        # 3 flashes in 10 s cannot identify a drift: the estimate (the clocks' prior within what the edges
        # allow) is the map's, with its 1-sigma, not identified, and the truth within 3 sigma of it
        srep = next(r for r in summary["steps"] if r["step"] == "sync" and r["camera"] == cam.name)
        true_drift = (clocks["video_fps"] / clocks["video_rate_true"] - 1) * 1e6
        assert not srep["drift_identified"] and 20.0 / 3 < srep["drift_sd_ppm"] <= srep["drift_prior_sd_ppm"] + 1e-6
        assert abs(srep["drift_ppm"] - true_drift) < 3 * srep["drift_sd_ppm"], (cam.name, srep["drift_ppm"], true_drift)
        assert srep["drift_bound_ppm"] == pytest.approx(3 * srep["drift_sd_ppm"])
        assert any("drift not identified" in w for w in srep["warnings"])
        b0 = clocks["mocap_rate"] / clocks["video_fps"]
        assert (srep["map_b"] / b0 - 1) * 1e6 == pytest.approx(srep["drift_ppm"], abs=1e-6)  # the map uses it


def srep_of(summary, camera):
    """The sync step's report of ``camera`` in an assemble summary."""
    return next(r for r in summary["steps"] if r["step"] == "sync" and r["camera"] == camera)


def test_refuses_a_wrong_led_box_and_writes_nothing(recording, tmp_path):
    seq, raw, summary, work = recording
    r = _cli("assemble", raw, "--out", tmp_path / "x", "--led-box", "0,0,8,8")
    assert r.returncode in (2, 4) and "Traceback" not in r.stderr and "sync Cam1" in r.stderr
    assert not list((tmp_path / "x").rglob("*.p"))


def test_refuses_clicks_that_do_not_fit(recording, tmp_path):
    seq, raw, summary, work = recording
    rows = (raw / "marker_clicks.csv").read_text().splitlines()
    head, body = rows[0], rows[1:]
    rng = np.random.default_rng(0)
    xy = [r.rsplit(",", 2) for r in body]
    perm = rng.permutation(len(body))
    bad = [f"{xy[i][0]},{xy[j][1]},{xy[j][2]}" for i, j in zip(range(len(body)), perm)]  # clicks swapped around
    (tmp_path / "bad.csv").write_text("\n".join([head] + bad) + "\n")
    r = _cli("assemble", raw, "--out", tmp_path / "y", "--clicks", tmp_path / "bad.csv")
    assert r.returncode == 4 and "extrinsics" in r.stderr, r.stderr
    assert not (tmp_path / "y" / "Pop3DMetadata.csv").exists()


def test_missing_board_views_named(recording, tmp_path):
    seq, raw, summary, work = recording
    copy = tmp_path / raw.name
    shutil.copytree(raw, copy, ignore=shutil.ignore_patterns("*.mp4"))
    shutil.rmtree(copy / "board" / "Cam3")
    (copy / "videos").mkdir(exist_ok=True)
    for v in (raw / "videos").glob("*.mp4"):
        (copy / "videos" / v.name).symlink_to(v)
    r = _cli("assemble", copy, "--out", tmp_path / "z")
    assert r.returncode == 2 and "board" in r.stderr and "Cam3" in r.stderr


def test_parse_led_box_and_clicks(tmp_path):
    assert parse_led_box("auto") == "auto" and parse_led_box("10, 20,30,40") == (10, 20, 30, 40)
    for bad in ("1,2,3", "a,b,c,d", "0,0,0,5"):
        with pytest.raises(Pop3dError, match="--led-box"):
            parse_led_box(bad)
    p = tmp_path / "c.csv"
    p.write_text("camera,frame,subject,marker,x,y\nCam1,3,b1,bp1,10.5,20\nCam1,x,b1,bp1,1,2\n")
    with pytest.raises(FormatError, match="line 3"):
        read_clicks(p)
    p.write_text("camera,frame,subject,marker,x,y\nCam1,3,b1,bp1,10.5,20\n../e,4,b1,bp1,1,2\n")
    with pytest.raises(FormatError, match="camera name"):
        read_clicks(p)
    p.write_text("frame,u_px,v_px\n1,2,3\n")
    with pytest.raises(FormatError, match="header"):
        read_clicks(p)


def test_markers_in_video_refine_all_cameras_together(recording, tmp_path):
    """--markers-in-video: markers found in every video, all cameras refined together; the drift of
    10 s is not identified (the markers' and the flashes' combined, the truth within 3 sigma), the offsets
    stay where the flashes allow, the poses within their stated uncertainty."""
    from pop3d.assemble import assemble
    from pop3d.assemble.joint import CLICKS_CHI2_LIMIT, markers_disagree

    seq, raw, _, _ = recording
    res = assemble(raw, tmp_path / "built", blobs=True)
    truth = json.loads((seq / "GroundTruth" / "truth.json").read_text())
    by_cam = {c.name: c for c in _cameras(truth)}
    rejected = [r.camera for r in res.reports if r.step == "extrinsics" and r.figures.get("markers_rejected")]
    assert len(rejected) <= 2, rejected  # the markers refine most cameras of this 640x360 session
    for cam in res.cameras:
        ext = next(r for r in res.reports if r.step == "extrinsics" and r.camera == cam.name).figures
        sync = next(r for r in res.reports if r.step == "sync" and r.camera == cam.name)
        erep = next(r for r in res.reports if r.step == "extrinsics" and r.camera == cam.name)
        if ext.get("markers_rejected"):  # fits the clicks worse: the flashes' and clicks' figures, said so
            assert ext["clicks_misfit_chi2"] > CLICKS_CHI2_LIMIT
            assert "n_blobs" in ext and "marker_lag_ms" not in sync.figures and "n_observations" not in ext
            assert any("fit the clicks worse" in w for w in erep.warnings)
            continue
        assert "n_blobs" in ext and ext["n_observations"] >= ext["n_clicks"]
        assert not markers_disagree(ext["clicks_misfit_chi2"], ext["clicks_compared"])  # the clicks agree with it
        lo, hi = sync.figures["flash_window_ms"]
        assert lo - 20 <= sync.figures["marker_lag_ms"] <= hi + 20
        f = sync.figures
        true_drift = (truth["clocks"]["video_fps"] / truth["clocks"]["video_rate_true"] - 1) * 1e6
        assert not f["drift_identified"] and 3 * f["drift_sd_ppm"] > 20.0  # 3 sigma outside 20 ppm: not identified
        assert f["drift_sd_ppm"] <= min(f["marker_drift_sd_ppm"], f["drift_prior_sd_ppm"]) + 1e-9  # both weigh in
        assert abs(f["drift_ppm"] - true_drift) < 3 * f["drift_sd_ppm"], (cam.name, f["drift_ppm"], true_drift)
        assert sync.figures["marker_sigma_inflation"] >= 1.0 and sync.figures["marker_lag_sd_ms"] > 0
        assert any("drift not identified" in w for w in sync.warnings)
        # the map's bound at the flashes: 3 sigma of the offset plus the drift's bound over the flashes
        bound, miss = sync.figures["marker_sync_bound_ms"], sync.figures["flash_edge_miss_ms"]
        assert bound >= 3 * sync.figures["marker_lag_sd_ms"]
        assert (bound > 2.0) == any("the markers found time" in w for w in sync.warnings)
        assert miss is None or miss >= 0.0
        # the reported uncertainty stays honest (at 640x360 a body's markers are 1 px apart: few are found)
        err = np.linalg.norm(cam.center - by_cam[cam.name].center)
        assert err < 4 * ext["centre_sd_mm"] + 10.0, (cam.name, err, ext["centre_sd_mm"])
