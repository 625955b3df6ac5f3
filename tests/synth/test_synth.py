"""The synthetic session generator (pop3d.synth, ``pop3d synth``)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
import pytest

from pop3d.io.csvtable import read_table
from pop3d.io.pipeline_files import read_raw_tracking
from pop3d.pickles import load_pickle
from pop3d.species import default_species, read_species
from pop3d.synth import run_synthesis, synthesize

TRIAL = "Sequence1_n02_"


@pytest.fixture(scope="session")
def nov(tmp_path_factory):
    """A 4K, 2-bird, 3 s session without video."""
    root = tmp_path_factory.mktemp("synth_nov")
    seq = synthesize(root, birds=2, seconds=3, seed=7, video=False, progress=False)
    return root, seq


def _gt(seq, name):
    return seq / "GroundTruth" / name


def _truth(seq) -> dict:
    return json.loads(_gt(seq, "truth.json").read_text())


def test_layout_complete(nov):
    root, seq = nov
    meta = (root / "Pop3DMetadata.csv").read_text().splitlines()
    assert meta[0] == "Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects"
    row = meta[1].split(",")
    date = row[4]
    assert len(date) == 8 and date.isdigit() and row[3] == "2"
    birds = row[5].split(";")
    assert len(birds) == 2 and all(b.endswith("_" + date[:4]) for b in birds)
    assert seq == root / "Pigeon02" / f"Sequence1_n02_{date}"
    t = seq.name
    for n in range(1, 5):
        for sub, suffix in (("CalibrationInfo", "Intrinsics.p"), ("CalibrationInfo", "Extrinsics.p"),
                            ("CalibrationInfo", "SyncArray.p"), ("Annotation", "Keypoint2D.csv"),
                            ("Annotation", "Keypoint2DFiltered.csv"), ("Annotation", "Keypoint3D.csv"),
                            ("Annotation", "BBox.csv"), ("Predictions", "DLC.csv"),
                            ("GroundTruth/Annotation", "Keypoint2D.csv"),
                            ("GroundTruth/Annotation", "BBox.csv")):
            assert (seq / sub / f"{t}-Cam{n}-{suffix}").is_file(), (sub, n, suffix)
        assert not (seq / "Videos" / f"{t}-Cam{n}.mp4").exists()
    data = seq / "POP3DAP_Data" / "Data"
    assert (data / "Raw3DTrackingData.csv").is_file()
    for b in birds:
        assert (data / f"{b}.mp").is_file() and (data / f"{b}.customFeatures.txt").is_file()
    for name in ("faults.csv", "mocap_faults.csv", "poses.npz", "templates.json", "visibility.npz",
                 "truth.json"):
        assert _gt(seq, name).is_file(), name
    K, D = load_pickle(seq / "CalibrationInfo" / f"{t}-Cam1-Intrinsics.p")
    assert K.shape == (3, 3) and D.shape == (1, 5) and 2500 < K[0, 0] < 2750
    r, tv = load_pickle(seq / "CalibrationInfo" / f"{t}-Cam1-Extrinsics.p")
    assert r.shape == (3, 1) and tv.shape == (3, 1)
    truth = _truth(seq)
    assert truth["seed"] == 7 and truth["jitter_mm_per_axis"] == [0.3, 0.3, 0.3]
    assert 29.96 < truth["clocks"]["video_rate_true"] < 29.98


def test_read_back_with_core_reader(nov):
    import pop3d

    _, seq_dir = nov
    seq = pop3d.read_sequence(seq_dir)
    assert seq.points3d.shape[1:] == (2, 17, 3) and seq.points2d.shape[0] == 4
    assert [c.size for c in seq.cameras] == [(3840, 2160)] * 4
    assert not seq.problems


def test_deterministic(tmp_path):
    a = synthesize(tmp_path / "a", birds=1, seconds=1, seed=11, video=False, progress=False)
    b = synthesize(tmp_path / "b", birds=1, seconds=1, seed=11, video=False, progress=False)
    c = synthesize(tmp_path / "c", birds=1, seconds=1, seed=12, video=False, progress=False)
    rel = [p.relative_to(a) for p in sorted(a.rglob("*")) if p.is_file() and p.suffix != ".json"]
    assert len(rel) > 30
    for r in rel:
        assert (a / r).read_bytes() == (b / r).read_bytes(), r
    raw = "POP3DAP_Data/Data/Raw3DTrackingData.csv"
    assert (a / raw).read_bytes() != (c / raw).read_bytes()


def _gt_points(seq, sp):
    t = read_table(seq / "GroundTruth" / "Annotation" / f"{seq.name}-Cam1-Keypoint3D.csv")
    return t.values.reshape(len(t.frames), -1, sp.n_points, 3)


def test_ground_truth_is_rigid_and_matches_templates(nov):
    _, seq = nov
    sp = default_species()
    pts = _gt_points(seq, sp)
    tmpl = json.loads(_gt(seq, "templates.json").read_text())
    birds = list(tmpl)
    for k, body in enumerate(sp.bodies):
        idx = sp.body_point_index(k)
        p = pts[:, :, idx]
        d = np.linalg.norm(p[:, :, :, None] - p[:, :, None, :], axis=-1)
        assert np.nanmax(np.ptp(d, axis=0)) < 1e-4
        for b, bird in enumerate(birds):
            q = np.array(list(tmpl[bird]["bodies"][body.prefix].values()))
            dq = np.linalg.norm(q[:, None] - q[None], axis=-1)
            np.testing.assert_allclose(d[0, b], dq, atol=1e-4)
    # anatomy: keel bottom above the floor, heads at pigeon height
    kb = pts[:, :, sp.point_index("bp_bottomKeel"), 2]
    hd = pts[:, :, sp.point_index("hd1"), 2]
    assert 40 < np.median(kb) < 100 and 200 < np.median(hd) < 300


def test_published_2d_and_bbox_follow_the_reference_rule(nov):
    _, seq = nov
    sp = default_species()
    t = seq.name
    p3 = read_table(seq / "Annotation" / f"{t}-Cam2-Keypoint3D.csv").values.reshape(-1, 2, 17, 3)
    p2 = read_table(seq / "Annotation" / f"{t}-Cam2-Keypoint2D.csv").values.reshape(-1, 2, 17, 2)
    box = read_table(seq / "Annotation" / f"{t}-Cam2-BBox.csv").values.reshape(-1, 2, 4)
    K, D = load_pickle(seq / "CalibrationInfo" / f"{t}-Cam2-Intrinsics.p")
    r, tv = load_pickle(seq / "CalibrationInfo" / f"{t}-Cam2-Extrinsics.p")
    flat = p3.reshape(-1, 3)
    ok = np.all(np.isfinite(flat), axis=1)
    proj = np.full((flat.shape[0], 2), np.nan)
    proj[ok] = cv2.projectPoints(flat[ok].astype(np.float32), r, tv, K, D)[0].reshape(-1, 2)
    proj = proj.reshape(p2.shape)
    inside = (proj[..., 0] >= 0) & (proj[..., 1] >= 0) & (proj[..., 0] <= 3840) & (proj[..., 1] <= 2160)
    np.testing.assert_allclose(p2[inside], proj[inside], atol=2e-3)
    assert np.all(np.isnan(p2[~inside]))
    beyond = (proj[..., 0] > 3840) | (proj[..., 1] > 2160) | np.isnan(proj[..., 0])
    markers = sp.point_is_marker
    n_checked = n_filled = 0
    for f in range(1, p3.shape[0]):
        for b in range(2):
            if not beyond[f, b, markers].any():
                x0, y0 = np.min(proj[f, b], axis=0)
                x1, y1 = np.max(proj[f, b], axis=0)
                lx, ly = max(x0 - 60, 0), max(y0 - 40, 0)
                want = [lx, ly, max(x1 + 60, 0) - lx, max(y1 + 60, 0) - ly]
                np.testing.assert_allclose(box[f, b], want, atol=2e-3)
                n_checked += 1
            else:
                np.testing.assert_array_equal(box[f, b], box[f - 1, b])
                n_filled += 1
    assert n_checked > 50 and n_filled > 0


def test_faults_consistent_with_mocap(nov):
    _, seq = nov
    sp = default_species()
    mocap = read_raw_tracking(seq / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv")
    tmpl = json.loads(_gt(seq, "templates.json").read_text())
    z = np.load(_gt(seq, "poses.npz"))
    assert np.array_equal(z["mocap_frames"], mocap.frames)
    faults = pd.read_csv(_gt(seq, "mocap_faults.csv"))
    marked = np.zeros(mocap.points.shape[:2], bool)
    jit = 0.3 * np.sqrt(3)
    for b, bird in enumerate(z["birds"]):
        for k, body in enumerate(sp.bodies):
            tm = np.array([tmpl[bird]["bodies"][body.prefix][m] for m in body.markers])
            true = np.einsum("tij,mj->tmi", z["R_mocap"][:, b, k], tm) + z["t_mocap"][:, b, k, None]
            cols = [mocap.index(f"{bird}_{m}") for m in body.markers]
            meas = mocap.points[:, cols]
            for _, row in faults[(faults.bird == bird) & (faults.body_part == body.prefix)].iterrows():
                i = int(row.mocap_frame) - mocap.first_frame
                j = body.markers.index(row.marker)
                marked[i, cols[j]] = True
                if row.kind == "dropout":
                    assert np.all(np.isnan(meas[i, j]))
                elif row["mode"] == "displaced_marker":
                    err = np.linalg.norm(meas[i, j] - true[i, j])
                    assert abs(err - row.size_mm) < 6 * jit and 5 - 6 * jit < err
                else:  # label swap or wrong correspondence: the other marker's position
                    o = body.markers.index(row.other_marker)
                    assert np.linalg.norm(meas[i, j] - true[i, o]) < 6 * jit
                    marked[i, cols[o]] = True
            clean = ~marked[:, cols]
            err = np.linalg.norm(meas - true, axis=-1)
            assert not np.isnan(err[clean]).any()
            assert err[clean].max() < 8 * 0.3 and np.std(meas[clean[:, 0], 0] - true[clean[:, 0], 0]) < 0.45
    video = pd.read_csv(_gt(seq, "faults.csv"))
    assert list(video.columns[:4]) == ["frame", "bird", "body_part", "kind"]
    ref = z["reference_mocap_frames"]
    assert np.array_equal(ref[video.frame.to_numpy()], video.mocap_frame.to_numpy())
    n_video = ref.size
    assert (video.kind == "corrupted_pose").sum() == round(0.03 * n_video)
    assert {"corrupted_pose", "label_swap", "dropout"} >= set(faults.kind)
    assert (faults.kind == "label_swap").any() and (faults.kind == "dropout").any()


def test_sync_arrays_mark_the_flashes(nov):
    _, seq = nov
    truth = _truth(seq)
    clk = truth["clocks"]
    v, m = load_pickle(seq / "CalibrationInfo" / f"{seq.name}-Cam3-SyncArray.p")
    assert v[0] == 0 and len(v) == len(m) >= 2 and np.all(np.diff(v) > 0)
    rate, t0 = clk["video_rate_true"], clk["video_t0"]
    onsets = np.array(clk["flash_times"])
    lit = lambda t: np.any((t >= onsets) & (t < onsets + clk["flash_duration"]))  # noqa: E731
    for vf in v:
        assert lit(t0 + vf / rate) and (vf == 0 or not lit(t0 + (vf - 1) / rate))
    mocap = read_raw_tracking(seq / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv")
    led = mocap.points[:, mocap.index("SyncBox_led1"), 0]
    rows = m - mocap.first_frame
    assert np.all(np.isfinite(led[rows])) and np.all(np.isnan(led[rows - 1]))
    assert np.isfinite(mocap.points[:, mocap.index("SyncBox_m1"), 0]).all()
    # the video and mo-cap frame of a flash lie within one sample of the true onset
    k = np.searchsorted(onsets, t0 + v / rate) - 1
    assert np.all(t0 + v / rate - onsets[k] < 1 / rate + 1e-9)
    assert np.all((m - mocap.first_frame) / 100.0 - onsets[k] < 0.01 + 1e-9)


def test_visibility_and_detector(nov):
    from pop3d.qa.predictions import read_dlc_csv

    _, seq = nov
    sp = default_species()
    z = np.load(_gt(seq, "visibility.npz"))
    vis, vp = z["visibility"], z["visibility_points"]
    F = read_table(seq / "Annotation" / f"{seq.name}-Cam1-Keypoint2D.csv").frames.size
    assert vis.shape == (4, F, 2, 9) and vp.shape == (4, F, 2, 17)
    assert not np.any(vp & ~z["in_image"])
    assert 0.3 < vis.mean() < 0.98
    gt = read_table(seq / "GroundTruth" / "Annotation" / f"{seq.name}-Cam1-Keypoint2D.csv")
    true = gt.values.reshape(F, 2, 17, 2)[:, :, sp.keypoint_point_index]
    det = read_dlc_csv(seq / "Predictions" / f"{seq.name}-Cam1-DLC.csv")
    assert det.individuals == list(z["birds"]) and det.bodyparts == list(sp.keypoint_names)
    err = np.linalg.norm(det.xy - true, axis=-1)
    gross = np.load(_gt(seq, "predictions_truth.npz"))["gross"][0]
    good = vis[0] & ~gross
    assert 1.0 < np.nanmedian(err[good]) < 6.0
    assert np.nanmedian(err[gross]) > 10.0
    assert np.nanmean(det.likelihood[good]) > 0.9 > np.nanmean(det.likelihood[~vis[0] & ~gross])


def test_species_file_drives_everything(tmp_path):
    sp_file = tmp_path / "lizard.toml"
    sp_file.write_text('name = "lizard"\n[[bodies]]\nname = "body"\nprefix = "bd"\n'
                       'markers = ["bd1", "bd2", "bd3"]\n'
                       '[[keypoints]]\nname = "bd_snout"\nbody = "bd"\n'
                       '[[keypoints]]\nname = "bd_tail"\nbody = "bd"\n')
    seq = synthesize(tmp_path / "out", birds=2, seconds=2, seed=3, video=False, progress=False,
                     species=sp_file)
    import pop3d

    s = pop3d.read_sequence(seq)
    assert s.species.point_names == ("bd1", "bd2", "bd3", "bd_snout", "bd_tail")
    assert s.points3d.shape[2:] == (5, 3) and np.isfinite(s.points3d).any()
    mocap = read_raw_tracking(seq / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv")
    assert len(mocap.labels) == 2 * 3 + 6
    assert set(pd.read_csv(_gt(seq, "mocap_faults.csv")).body_part) == {"bd"}
    assert read_species(seq / "POP3DAP_Data" / "species.toml").name == "lizard"


def test_cli_json_and_errors(tmp_path, capsys):
    from pop3d.cli import main

    assert main(["synth", str(tmp_path / "x"), "--birds", "1", "--seconds", "1", "--no-video",
                 "--json", "--resolution", "960x540"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["resolution"] == [960, 540] and out["video"] is False and len(out["birds"]) == 1
    assert main(["synth", str(tmp_path / "y"), "--resolution", "961x540", "--no-video"]) == 2
    assert "resolution" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "z"), "--seconds", "1201", "--no-video"]) == 2
    assert "--seconds must be 0.5-1200" in capsys.readouterr().err


def test_sessions_up_to_the_papers_longest_are_accepted():
    from pop3d.synth import _check

    assert _check(10, 1200, (3840, 2160), 0.03) == (3840, 2160)  # 20 min, 35,964 frames


def _beak_scene(cam, rng):
    """One bird whose beak sits at a corner-ish pixel 1.5 m from the camera."""
    from pop3d.synth.birds import body_roles, make_templates

    sp = default_species()
    tp = make_templates(sp, ["1_0101"], rng)
    target = np.array([[[0.11 * cam.size[0], 0.13 * cam.size[1]]]])
    ray = cv2.undistortPoints(target, cam.K, cam.dist, criteria=(3, 50, 1e-12)).ravel()
    beak_cam = np.array([ray[0], ray[1], 1.0]) * 1500.0
    beak = cam.R.T @ (beak_cam - cam.tvec)
    R = np.eye(3)
    head_t = beak - tp[0].body_points[1][sp.body_point_index(1).tolist().index(sp.point_index("hd_beak"))]
    trunk_t = head_t - [95.0, 0.0, 52.0]
    poses = (np.broadcast_to(R, (1, 1, 2, 3, 3)).copy(), np.array([[[trunk_t, head_t]]]))
    return sp, tp, body_roles(sp), poses, beak


def test_rendered_beak_matches_cv2_projectpoints():
    from pop3d.synth.mocap import SyncBox
    from pop3d.synth.render import CameraRenderer, floor_texture
    from pop3d.synth.rig import ARENA, make_rig
    from pop3d.synth.scene import bird_primitives

    rng = np.random.default_rng(5)
    cam = make_rig(rng, (1920, 1080))[0]
    sp, tp, roles, poses, beak = _beak_scene(cam, rng)
    prims = bird_primitives(sp, tp, roles, poses, probe=True)
    r = CameraRenderer(cam, ARENA, SyncBox(), floor_texture(rng, 256))
    img = r.render(prims, r.prepare(prims), 0, False).astype(float)
    b, g, rr = img[..., 0], img[..., 1], img[..., 2]
    w = np.clip(np.minimum(b, rr) - g - 60, 0, None)
    assert w.sum() > 0
    ys, xs = np.mgrid[:img.shape[0], :img.shape[1]]
    found = np.array([np.sum(w * xs) / w.sum(), np.sum(w * ys) / w.sum()])
    want = cv2.projectPoints(beak[None], cam.rvec, cam.tvec, cam.K, cam.dist)[0].ravel()
    pinhole = cv2.projectPoints(beak[None], cam.rvec, cam.tvec, cam.K, None)[0].ravel()
    assert np.linalg.norm(want - pinhole) > 3.0  # distortion matters at this pixel
    assert np.linalg.norm(found - want) < 1.0, (found, want)
    assert r.map_residual < 1e-3


@pytest.mark.video
def test_video_session(tmp_path):
    import av

    seq, summary = run_synthesis(tmp_path, birds=1, seconds=1, seed=2, resolution=(320, 180),
                                 progress=False, workers=1)
    truth = _truth(seq)
    v, _ = load_pickle(seq / "CalibrationInfo" / f"{seq.name}-Cam1-SyncArray.p")
    for cam in truth["cameras"]:
        path = seq / "Videos" / f"{seq.name}-{cam['name']}.mp4"
        with av.open(str(path)) as c:
            s = c.streams.video[0]
            assert (s.codec_context.name, s.width, s.height) == ("h264", 320, 180)
            assert s.average_rate == 30000 / 1001 or float(s.average_rate) == pytest.approx(29.97, abs=0.01)
            frames = [f.to_ndarray(format="bgr24") for f in c.decode(s)]
        assert len(frames) == summary["video_frames"] == cam["frames"]
        x, y = (int(round(p)) for p in cam["led_px"])
        if 2 <= x < 318 and 2 <= y < 178:
            lum = [f[y - 1:y + 2, x - 1:x + 2].mean() for f in frames]
            assert lum[v[1]] > lum[v[1] - 1] + 40  # the LED lights at the second flash
