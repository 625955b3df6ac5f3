"""Round trips of every export format (labels only): read back, undo crop and scale, compare.

Keypoints must come back within 0.01 px of the source (published or propagated) ones.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import yaml

from pop3d.export.boxes import CropWindow, from_crop
from pop3d.export.demo import write_demo_sequence
from pop3d.export.loading import load_sources
from pop3d.export.records import CropSettings
from pop3d.export.run import ExportOptions, run_export
from pop3d.export.select import SelectOptions

TOL = 0.01


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    write_demo_sequence(root, n_frames=24, n_birds=2, videos=False)
    write_demo_sequence(root, n_frames=12, n_birds=1, videos=False, sequence=2, seed=5)
    return root


@pytest.fixture(scope="module")
def sources(root):
    return load_sources(root)


def _export(sources, tmp_path, fmt, crop=False, split="frame", **kw):
    opt = ExportOptions(fmt, tmp_path / fmt, SelectOptions(crop=crop, split_by=split, split_block=6,
                                                           max_overlap=None, **kw),
                        CropSettings(margin=0.3, size=96), images=None)
    return run_export(sources, opt, progress=False), tmp_path / fmt


def _truth(sources, seq, cam, frame, bird):
    src = next(s for s in sources if s.name == seq)
    c = src.camera_names.index(cam)
    return src.points2d[c, src.frame_row([frame])[0], src.birds.index(bird)]


def _index(out):
    df = pd.read_csv(out / "images.csv", dtype={"bird": str}, keep_default_na=False)
    return {r.file: r for r in df.itertuples()}


def _window(row):
    if row.crop_side == "":
        return None
    return CropWindow(int(row.crop_x0), int(row.crop_y0), int(row.crop_side), int(row.crop_out))


def test_sources_come_from_the_published_layout(sources):
    assert [s.name for s in sources] == ["Sequence1_n02_01072022", "Sequence2_n01_01072022"]
    assert all(s.keypoint_source == "published" for s in sources)
    assert sources[0].visibility_source == "estimated"
    assert sources[0].recording == "training_01072022_01"


@pytest.mark.parametrize("crop", [False, True])
def test_coco_round_trip_and_pycocotools(sources, tmp_path, crop):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    from pop3d.export.coco import read_coco_keypoints

    summary, out = _export(sources, tmp_path, "coco", crop)
    n = 0
    for a in read_coco_keypoints(out / "annotations.json"):
        ok = a["visibility"] > 0
        t = _truth(sources, a["sequence"], a["camera"], a["frame"], a["bird"])
        assert np.abs(a["keypoints"][ok] - t[ok]).max() < TOL
        n += int(ok.sum())
    assert n > 100
    gt = COCO(str(out / "annotations.json"))
    assert len(gt.getImgIds()) == sum(c["images"] for c in summary["counts"].values())
    for split in ("train", "val", "test"):
        sub = json.loads((out / f"annotations_{split}.json").read_text())
        assert {im["split"] for im in sub["images"]} == {split}
    cat = gt.loadCats(1)[0]
    names = cat["keypoints"]
    assert names[0] == "hd_beak"
    # 1-based skeleton, as COCO: beak (1) - nose (2)
    assert [1, 2] in cat["skeleton"] and min(min(e) for e in cat["skeleton"]) == 1
    assert [[names[a - 1], names[b - 1]] for a, b in cat["skeleton"]] == \
        [list(e) for e in sources[0].species.skeleton]
    # the ground truth scored against itself gives AP 1 (boxes, areas, keypoints consistent)
    dets = [{**a, "score": 1.0} for a in gt.dataset["annotations"]]
    ev = COCOeval(gt, gt.loadRes(dets), "keypoints")
    ev.params.kpt_oks_sigmas = np.full(len(cat["keypoints"]), 0.05)
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert ev.stats[0] == pytest.approx(1.0)


def test_coco_visibility_is_occlusion_aware(sources, tmp_path):
    _, out = _export(sources, tmp_path, "coco", split=None)
    data = json.loads((out / "annotations.json").read_text())
    v = np.array([a["keypoints"][2::3] for a in data["annotations"]])
    assert set(np.unique(v)) <= {0, 1, 2} and (v == 2).any()
    src = sources[0]
    assert (src.visibility == 1).sum() == 0 or (v == 1).any()


@pytest.mark.parametrize("fmt", ["yolo-pose", "yolo"])
@pytest.mark.parametrize("crop", [False, True])
def test_yolo_round_trip(sources, tmp_path, fmt, crop):
    from pop3d.export.yolo import label_path, read_yolo_labels

    _, out = _export(sources, tmp_path, fmt, crop)
    data = yaml.safe_load((out / "data.yaml").read_text())
    K = len(sources[0].keypoint_names)
    if fmt == "yolo-pose":
        assert data["kpt_shape"] == [K, 3]
        names = list(sources[0].keypoint_names)
        flip = data["flip_idx"]
        assert names[flip[names.index("hd_leftEye")]] == "hd_rightEye"
        assert sorted(flip) == list(range(K))
    else:
        assert "kpt_shape" not in data
    index = _index(out)
    checked = 0
    for rel, row in index.items():
        w, h = (int(row.crop_out),) * 2 if row.crop_side != "" else (480, 270)
        nk = K if fmt == "yolo-pose" else 0
        boxes, kp, vis = read_yolo_labels(out / label_path(rel), w, h, nk)
        assert (boxes[:, :2] >= -1e-6).all() and (boxes[:, 0] + boxes[:, 2] <= w + 1e-6).all()
        if fmt != "yolo-pose" or row.crop_side == "":
            continue
        t = _truth(sources, row.sequence, row.camera, row.frame, row.bird)
        ok = vis[0] > 0
        assert np.abs(from_crop(kp[0], _window(row))[ok] - t[ok]).max() < TOL
        checked += 1
    assert checked > 0 or fmt == "yolo" or not crop


def test_yolo_pose_full_frame_round_trip(sources, tmp_path):
    from pop3d.export.yolo import label_path, read_yolo_labels

    _, out = _export(sources, tmp_path, "yolo-pose", split=None)
    coco_sel = run_export(sources, ExportOptions("coco", tmp_path / "c", SelectOptions(
        max_overlap=None), images=None), progress=False)
    assert coco_sel["counts"]["all"]["images"] == len(_index(out))
    for rel, row in list(_index(out).items())[:40]:
        src = next(s for s in sources if s.name == row.sequence)
        _, kp, vis = read_yolo_labels(out / label_path(rel), 480, 270, 9)
        c, r = src.camera_names.index(row.camera), src.frame_row([row.frame])[0]
        # rows follow the bird order of the image's instances
        truth = src.points2d[c, r][(src.visibility[c, r] > 0).any(-1)]
        ok = vis > 0
        assert np.abs(kp[ok] - truth[ok]).max() < TOL


@pytest.mark.parametrize("crop", [False, True])
def test_dlc_round_trip_as_deeplabcut_reads_it(sources, tmp_path, crop):
    _, out = _export(sources, tmp_path, "dlc", crop)
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["multianimalproject"] is (not crop)
    index = _index(out)
    h5s = sorted((out / "labeled-data").glob("*/CollectedData_pop3d.h5"))
    assert len(h5s) == 2 * 4
    checked = 0
    for h5 in h5s:
        df = pd.read_hdf(h5)
        levels = 4 if cfg["multianimalproject"] else 3
        csv = pd.read_csv(h5.with_suffix(".csv"), header=list(range(levels)), index_col=[0, 1, 2])
        np.testing.assert_allclose(csv.to_numpy(), df.to_numpy(), atol=1e-9)
        assert list(df.columns.names)[-2:] == ["bodyparts", "coords"]
        assert df.index[0][0] == "labeled-data" and df.index[0][1] == h5.parent.name
        if not cfg["multianimalproject"]:
            assert cfg["bodyparts"] == list(df.columns.get_level_values("bodyparts").unique())
        for key, vals in df.iterrows():
            row = index["/".join(key)]
            arr = vals.to_numpy().reshape(-1, 9, 2)
            src = next(s for s in sources if s.name == row.sequence)
            if cfg["multianimalproject"]:
                ids = list(df.columns.get_level_values("individuals").unique())
                for slot, a in zip(ids, arr):
                    bird = json.loads((out / "splits.json").read_text())["individual_slots"]
                    inv = {v: k for k, v in bird[row.sequence].items()}
                    if slot not in inv:
                        assert np.isnan(a).all()
                        continue
                    t = _truth(sources, row.sequence, row.camera, row.frame, inv[slot])
                    ok = ~np.isnan(a[:, 0])
                    assert np.abs(a[ok] - t[ok]).max() < TOL
                    checked += int(ok.sum())
            else:
                a = from_crop(arr[0], _window(row))
                t = _truth(sources, row.sequence, row.camera, row.frame, row.bird)
                ok = ~np.isnan(a[:, 0])
                assert np.abs(a[ok] - t[ok]).max() < TOL
                checked += int(ok.sum())
            assert src is not None
    assert checked > 100


def test_n6000_json_round_trip(sources, tmp_path):
    _, out = _export(sources, tmp_path, "n6000")
    data = json.loads((out / "Annotation" / "Train-3D.json").read_text())
    d2 = json.loads((out / "Annotation" / "Train-2D.json").read_text())
    assert data["info"]["TotalImages"] == len(data["Annotations"]) == len(d2["Annotations"]) > 0
    assert (out / "Calibration" / "Sequence1_n02_01072022-Cam1-Intrinsics.p").exists()
    names = data["info"]["Keypoints"]
    for e, e2 in zip(data["Annotations"], d2["Annotations"]):
        cam0 = e["CameraData"][0]
        seq, frame = cam0["Path"].split("/")[-1].rsplit("-F", 1)
        frame = int(frame.split(".")[0])
        src = next(s for s in sources if s.name == seq)
        r = src.frame_row([frame])[0]
        for bird, kps in e["Keypoint3D"].items():
            p3 = np.array([kps.get(n) or [np.nan] * 3 for n in names], dtype=float)
            np.testing.assert_allclose(p3, src.points3d[r, src.birds.index(bird)], atol=1e-5)
        for cd in e["CameraData"]:
            assert cd["Path"].startswith("Train/" + cd["CamName"] + "/")
            for bird, kps in cd["Keypoint2D"].items():
                t = _truth(sources, seq, cd["CamName"], frame, bird)
                for k, n in enumerate(names):
                    if kps.get(n) is not None:
                        assert np.abs(np.array(kps[n]) - t[k]).max() < TOL
                x1, y1, x2, y2 = cd["BBox"][bird]
                assert x1 < x2 and y1 < y2
        assert e2["Path"].startswith("Train/MixedViews/Cam")


def test_lift3d_round_trip(sources, tmp_path):
    from pop3d.export.lift3d import read_lift3d

    _, out = _export(sources, tmp_path, "lift3d")
    index = json.loads((out / "lift3d" / "index.json").read_text())
    assert {e["split"] for e in index} == {"train", "val", "test"}
    for e in index:
        z = read_lift3d(out / e["file"])
        src = next(s for s in sources if s.name == e["sequence"])
        rows = src.frame_row(z["frames"])
        np.testing.assert_allclose(z["points3d"], src.points3d[rows], equal_nan=True)
        ok = z["visibility"] > 0
        assert np.abs(z["points2d"][ok] - src.points2d[:, rows][ok]).max() < TOL
        # the calibration reprojects the 3D onto the 2D
        from pop3d.camera import Camera
        for c in range(len(z["camera_names"])):
            cam = Camera(z["K"][c], z["dist"][c], z["rvec"][c], z["tvec"][c], z["image_size"][c])
            proj = cam.project(z["points3d"])
            assert np.abs(proj[ok[c]] - z["points2d"][c][ok[c]]).max() < TOL


def test_3dpop_layout_reads_back(sources, tmp_path, root):
    import pop3d

    summary, out = _export(sources, tmp_path, "3dpop", every=3)
    seq_dir = out / "Pigeon02" / "Sequence1_n02_01072022"
    back = pop3d.read_sequence(seq_dir)
    orig = pop3d.read_sequence(root / "Pigeon02" / "Sequence1_n02_01072022")
    kept = np.arange(orig.n_frames) % 3 == 0
    np.testing.assert_allclose(back.points3d[kept], orig.points3d[kept], atol=1e-5, equal_nan=True)
    assert np.abs(np.nan_to_num(back.points2d[:, kept] - orig.points2d[:, kept])).max() < TOL
    assert np.isnan(back.points3d[~kept]).all()
    train = sorted((seq_dir / "TrainingSplit" / "Train").glob("*-Cam1-Keypoint2D.csv"))
    assert len(train) == 1
    tab = pd.read_csv(train[0])
    assert set(tab["frame"] % 3) == {0}
    assert (out / "Pop3DMetadata.csv").exists()


def test_manifest_records_inputs_and_parameters(sources, tmp_path):
    summary, out = _export(sources, tmp_path, "coco", crop=True, n_random=5, seed=9)
    man = json.loads((out / "manifest.json").read_text())
    assert man["format"] == "coco" and man["selection"]["seed"] == 9
    assert man["selection"]["n_random"] == 5
    assert man["software"]["pop3d"]
    assert any(p["path"].endswith("Cam1-Keypoint2D.csv") and len(p["sha256"]) == 64
               for p in man["inputs"])
    assert {o["path"] for o in man["outputs"]} >= {"annotations.json", "annotations_train.json"}
    assert man["counts"] == summary["counts"]
