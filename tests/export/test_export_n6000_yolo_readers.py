"""N6000 loads as the official 3D-POP ``ImageReader`` parses it; a moved YOLO export still
resolves its images the way Ultralytics does."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

import pop3d
from pop3d.cli import main
from pop3d.export.demo import demo_source, write_demo_sequence
from pop3d.export.select import SelectOptions, select
from pop3d.pickles import load_pickle

pytestmark = pytest.mark.video


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory):
    return write_demo_sequence(tmp_path_factory.mktemp("vid"), n_frames=12, n_birds=2)


def _image_reader_check(json_path, root, n_cams):
    """What ImageReader (3D type) does with every entry: paths, calibration, drawing, GT."""
    data = json.loads(Path(json_path).read_text())
    info = data["info"]
    assert {"Description", "Collated by", "Date", "TotalImages"} <= set(info)
    assert info["TotalImages"] == len(data["Annotations"]) > 0
    for ann in data["Annotations"]:
        cams = ann["CameraData"]
        assert [c["CamName"] for c in cams] == [f"Cam{i + 1}" for i in range(n_cams)]
        code = os.path.basename(cams[0]["Path"]).split("-")[0]        # GetSequenceCode
        for i in range(n_cams):                                          # GetIntrinsics
            K, dist = load_pickle(Path(root) / "Calibration" / f"{code}-Cam{i + 1}-Intrinsics.p")
            assert np.asarray(K).shape == (3, 3)
        for cam in cams:                                                 # CheckAnnotations
            assert (Path(root) / cam["Path"]).is_file()
            for bird, kps in cam["Keypoint2D"].items():
                for pts in kps.values():
                    round(pts[0]), round(pts[1])
                x1, y1, x2, y2 = cam["BBox"][bird]
                assert x2 > x1 and y2 > y1
        gt = np.array(list(ann["Keypoint3D"].values()))                  # GetGTArray
        assert gt.size == len(ann["BirdID"])


def test_n6000_loads_in_the_image_reader(seq_dir, tmp_path):
    out = tmp_path / "n6000"
    assert main(["export", str(seq_dir), "--format", "n6000", "--out", str(out), "--every", "3",
                 "--split", "frame", "--split-block", "2", "--fractions", "0.5,0.5,0"]) == 0
    files = sorted((out / "Annotation").glob("*-3D.json"))
    assert [f.name for f in files] == ["Train-3D.json", "Val-3D.json"]
    for f in files:
        _image_reader_check(f, out, 4)
        text = f.read_text()
        assert "null" not in text and "NaN" not in text
    for f in (out / "Annotation").glob("*-2D.json"):
        for ann in json.loads(f.read_text())["Annotations"]:
            assert (out / ann["Path"]).is_file()
            for kps in ann["Keypoint2D"].values():
                assert all(v is not None for v in kps.values())


def test_n6000_frame_lists_every_camera_even_without_birds():
    src = demo_source(6, 1, birds=("452_0107",))
    src.visibility[2, 3] = 0                         # Cam3 sees nothing in frame 3
    src.partial[0, 4] = True                         # Cam1 has a half-visible bird in frame 4
    sel = select([src], SelectOptions(max_overlap=None, whole_frames=True))
    rows = sel.images["row"]
    for r in np.unique(rows):
        assert sorted(sel.images["camera"][rows == r].tolist()) == [0, 1, 2, 3]
    assert 3 in rows.tolist() and 4 not in rows.tolist()
    frame3 = np.flatnonzero(rows == 3)
    cams_with_birds = {int(sel.images["camera"][i]) for i in sel.instances["image"]
                       if rows[i] == 3}
    assert cams_with_birds == {0, 1, 3} and frame3.size == 4
    assert sel.excluded["partial"] == 1 and sel.excluded["other_view"] == 3


def test_n6000_nulls_on_request(seq_dir, tmp_path):
    out = tmp_path / "n"
    assert main(["export", str(seq_dir), "--format", "n6000", "--out", str(out), "--no-images",
                 "--every", "4", "--n6000-nulls", "--min-keypoints", "1"]) == 0
    ann = json.loads((out / "Annotation" / "All-3D.json").read_text())["Annotations"]
    names = ann[0]["CameraData"][0]["Keypoint2D"]
    assert all(len(kp) == 9 for kp in names.values())


def test_moved_yolo_export_still_finds_its_images(seq_dir, tmp_path):
    out = tmp_path / "yolo"
    assert main(["export", str(seq_dir), "--format", "yolo-pose", "--out", str(out), "--every",
                 "4"]) == 0
    moved = tmp_path / "elsewhere" / "yolo-moved"
    moved.parent.mkdir()
    shutil.move(out, moved)
    data = yaml.safe_load((moved / "data.yaml").read_text())
    # Ultralytics: root = data["path"] if given (relative = below its datasets_dir), else the
    # folder of data.yaml.
    assert "path" not in data
    root = moved
    images = sorted((root / data["train"]).rglob("*.jpg"))
    assert images
    for img in images:                               # Ultralytics' img2label_paths
        label = Path(str(img).replace(f"{os.sep}images{os.sep}", f"{os.sep}labels{os.sep}"))
        assert label.with_suffix(".txt").is_file()


def test_n6000_without_nulls_reads_back_in_pop3d_with_nan(tmp_path):
    from pop3d.export.run import ExportOptions, run_export

    src = demo_source(6, 2)
    src.visibility[:, :, 0, 0] = 0                   # hd_beak of the first bird never labelled
    opt = ExportOptions("n6000", tmp_path / "n", SelectOptions(max_overlap=None,
                                                              exclude_partial=False),
                        images=None)
    run_export([src], opt, progress=False)
    back = pop3d.read_n6000(tmp_path / "n" / "Annotation" / "All-3D.json")
    assert back.images
    for img in back.images:
        frame = int(img.views[0]["path"].rsplit("-F", 1)[1].split(".")[0])
        r = src.frame_row([frame])[0]
        for c, view in enumerate(img.views):
            assert view["camera"] == src.camera_names[c]
            for bi, bird in enumerate(img.birds):
                b = src.birds.index(bird)
                got, want = view["keypoints2d"][bi], src.points2d[c, r, b]
                lab = src.visibility[c, r, b] > 0
                if not np.isfinite(view["bbox"][bi]).any():
                    continue                          # bird not labelled in this view
                assert np.isnan(got[~lab]).all()
                np.testing.assert_allclose(got[lab], want[lab], atol=1e-4)
        assert np.isnan(view["keypoints2d"][img.birds.index(src.birds[0]), 0]).all()
