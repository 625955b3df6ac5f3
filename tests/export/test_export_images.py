"""Image extraction of pop3d.export: frame exactness, keypoints on the bird, resume, CLI."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pop3d.cli import main
from pop3d.export.boxes import CropWindow, from_crop
from pop3d.export.demo import write_demo_sequence
from pop3d.export.loading import load_sources
from pop3d.export.run import ExportOptions, run_export
from pop3d.export.images import JOURNAL, ImageSettings
from pop3d.export.records import CropSettings
from pop3d.export.select import SelectOptions
from pop3d.video.testvideo import read_barcode

pytestmark = pytest.mark.video


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory):
    return write_demo_sequence(tmp_path_factory.mktemp("vid"), n_frames=16, n_birds=2)


@pytest.fixture(scope="module")
def sources(seq_dir):
    return load_sources(seq_dir)


def test_cli_coco_writes_annotations_and_the_images_it_names(seq_dir, tmp_path, capsys):
    out = tmp_path / "coco"
    rc = main(["export", str(seq_dir), "--format", "coco", "--out", str(out), "--every", "3",
               "--split", "frame", "--split-block", "4", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    data = json.loads((out / "annotations.json").read_text())
    assert len(data["images"]) == sum(c["images"] for c in summary["counts"].values()) > 0
    for split in summary["counts"]:
        assert (out / f"annotations_{split}.json").exists()
    for im in data["images"]:
        img = cv2.imread(str(out / im["file_name"]))
        assert img.shape == (im["height"], im["width"], 3)
        # frame exact: the frame number drawn in the video is the one named
        assert read_barcode(img[..., ::-1]) == im["frame"]
    assert (out / "manifest.json").exists()


def test_dry_run_prints_counts_and_writes_nothing(seq_dir, tmp_path, capsys):
    rc = main(["export", str(seq_dir), "--format", "yolo-pose", "--out", str(tmp_path / "d"),
               "--split", "frame", "--split-block", "4", "--dry-run"])
    text = capsys.readouterr().out
    assert rc == 0 and "train:" in text and "images" in text and "leakage" in text
    assert not (tmp_path / "d").exists()


def test_cli_user_errors_are_one_line(seq_dir, tmp_path, capsys):
    assert main(["export", str(seq_dir), "--format", "coco"]) == 2
    assert "--out is required" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nope"), "--format", "coco", "--dry-run"]) == 2
    assert main(["export", str(seq_dir), "--format", "coco", "--dry-run", "--cameras", "X"]) == 2
    assert "unknown camera" in capsys.readouterr().err


def _palette(species):
    return np.array([[0, 0, 0]] + [k.rgb for k in species.keypoints], dtype=float)


def test_crop_keypoints_sit_on_the_painted_bird(sources, tmp_path):
    """The pixel under an exported beak has the beak's colour (video painted independently)."""
    src = sources[0]
    opt = ExportOptions("coco", tmp_path / "crop", SelectOptions(crop=True, max_overlap=None,
                                                                 exclude_partial=False),
                        CropSettings(margin=0.5, size=128), ImageSettings(format="png"))
    run_export(sources, opt, progress=False)
    data = json.loads((tmp_path / "crop" / "annotations.json").read_text())
    images = {im["id"]: im for im in data["images"]}
    pal = _palette(src.species)
    beak = list(src.keypoint_names).index("hd_beak")
    hits = total = 0
    for a in data["annotations"]:
        im = images[a["image_id"]]
        x, y, v = a["keypoints"][3 * beak: 3 * beak + 3]
        c, r = src.camera_names.index(im["camera"]), src.frame_row([im["frame"]])[0]
        others = src.points2d[c, r].reshape(-1, 2)
        d = np.linalg.norm(others - src.points2d[c, r, src.birds.index(a["bird"]), beak], axis=1)
        # isolated visible beaks only: no other disc (r = 2 px) covers the beak's centre
        if v != 2 or np.sort(np.nan_to_num(d, nan=1e9))[1] < 3.5:
            continue
        img = cv2.imread(str(tmp_path / "crop" / im["file_name"]))[..., ::-1].astype(float)
        px = img[int(round(y)), int(round(x))]
        hits += int(np.argmin(((pal - px) ** 2).sum(1)) == beak + 1)
        total += 1
        # and the crop transform maps back onto the source keypoint
        back = from_crop(np.array([x, y]), CropWindow(*im["crop"]))
        assert np.abs(back - src.points2d[c, r, src.birds.index(a["bird"]), beak]).max() < 0.01
    assert total >= 10 and hits / total >= 0.9, (hits, total)


@pytest.mark.parametrize("jobs", [1, 2])
def test_resume_after_interruption(sources, tmp_path, jobs):
    out = tmp_path / "resume"
    opt = ExportOptions("yolo-pose", out, SelectOptions(crop=True, max_overlap=None),
                        CropSettings(size=64), ImageSettings(format="png", jobs=jobs))

    class Stop(Exception):
        pass

    seen = []

    def stop_after_5(rec):
        seen.append(rec.file_name)
        if len(seen) == 5:
            raise Stop

    with pytest.raises(Stop):
        run_export(sources, opt, progress=False, on_image=stop_after_5)
    assert not (out / "manifest.json").exists() and not (out / "data.yaml").exists()
    done = (out / JOURNAL).read_text().splitlines()
    n_all = run_export(sources, opt, dry_run=True)["counts"]["all"]["images"]
    if jobs == 1:
        assert len(done) == 5
    else:                                  # the other thread stops at its next image
        assert 5 <= len(done) < n_all
    # a half-written image (not journaled) must not count as done
    victim = out / seen[0]
    first_bytes = victim.read_bytes()
    stray = sorted(out.glob("images/**/*.png"))
    assert all(p.stat().st_size > 0 for p in stray)
    summary = run_export(sources, opt, progress=False)
    total = sum(c["images"] for c in summary["counts"].values())
    assert summary["images"]["skipped"] == len(done)
    assert summary["images"]["written"] == total - len(done)
    assert victim.read_bytes() == first_bytes
    assert (out / "manifest.json").exists() and (out / "data.yaml").exists()
    assert len(list(out.glob("images/**/*.png"))) == total
    assert not list(out.glob("images/**/.*.tmp"))


def test_stale_journal_entry_without_file_is_redone(sources, tmp_path):
    out = tmp_path / "stale"
    opt = ExportOptions("coco", out, SelectOptions(frame_range=(0, 2), max_overlap=None),
                        images=ImageSettings(format="png", jobs=1))
    run_export(sources, opt, progress=False)
    data = json.loads((out / "annotations.json").read_text())
    lost = out / data["images"][0]["file_name"]
    lost.unlink()
    again = run_export(sources, opt, progress=False)
    assert again["images"]["written"] == 1 and lost.exists()


def test_parallel_and_serial_exports_are_identical(sources, tmp_path):
    files = {}
    for jobs in (1, 2):
        out = tmp_path / f"j{jobs}"
        run_export(sources, ExportOptions("dlc", out, SelectOptions(every=5, max_overlap=None),
                                          images=ImageSettings(jobs=jobs)), progress=False)
        files[jobs] = {p.relative_to(out): p.read_bytes() for p in out.glob("labeled-data/*/*.png")}
    assert files[1] and files[1] == files[2]


@pytest.fixture(scope="module")
def synth_seq(tmp_path_factory):
    from pop3d.synth import run_synthesis

    seq_dir, _ = run_synthesis(tmp_path_factory.mktemp("synth"), birds=2, seconds=3.0, seed=3,
                               resolution=(480, 270), video=True, progress=False)
    return seq_dir


def test_synthetic_session_crops_have_keypoints_on_the_rendered_bird(synth_seq, tmp_path):
    """Visible backpack keypoints land on the grey rendered bird, not on the sandy floor."""
    src = load_sources(synth_seq)[0]
    assert src.visibility_source == "ground-truth"
    out = tmp_path / "synth"
    run_export([src], ExportOptions("coco", out, SelectOptions(crop=True, every=10),
                                    CropSettings(margin=0.5, size=0), ImageSettings(format="png")),
               progress=False)
    data = json.loads((out / "annotations.json").read_text())
    names = data["categories"][0]["keypoints"]
    images = {im["id"]: im for im in data["images"]}
    body = [k for k, n in enumerate(names) if n in ("bp_leftShoulder", "bp_rightShoulder",
                                                    "bp_topKeel")]
    on_bird, floor = [], []
    from pop3d.video.reader import VideoReader
    for a in data["annotations"]:
        im = images[a["image_id"]]
        img = cv2.imread(str(out / im["file_name"])).astype(int)
        kp = np.asarray(a["keypoints"], dtype=float).reshape(-1, 3)
        for k in body:
            x, y, v = kp[k]
            if v == 2:
                b, _, r = img[int(round(y)), int(round(x))]
                on_bird.append(r - b)
        for y, x in ((1, 1), (1, -2), (-2, 1), (-2, -2)):
            b, _, r = img[y, x]
            floor.append(r - b)
        # crops at source resolution are exact copies of the frame
        if len(on_bird) < 8:
            c = src.camera_names.index(im["camera"])
            with VideoReader(src.video_paths[c]) as rd:
                frame = rd.read(im["frame"], format="bgr24")
            x0, y0, side, _ = im["crop"]
            xs, ys = max(x0, 0), max(y0, 0)
            patch = frame[ys:y0 + side, xs:x0 + side]
            np.testing.assert_array_equal(img[ys - y0:ys - y0 + patch.shape[0],
                                              xs - x0:xs - x0 + patch.shape[1]], patch)
    # the rendered bird is grey (R ~ B), the floor is sand (R - B ~ 50)
    assert len(on_bird) >= 20
    assert np.median(on_bird) < 20 < 35 < np.median(floor), (np.median(on_bird), np.median(floor))


def test_reexport_with_a_smaller_selection_removes_stale_images(sources, tmp_path):
    out = tmp_path / "again"
    for every in (2, 4):
        summary = run_export(sources, ExportOptions("yolo", out, SelectOptions(every=every,
                                                                               max_overlap=None),
                                                    images=ImageSettings(jobs=1)), progress=False)
    n = summary["counts"]["all"]["images"]
    assert summary["images"]["pruned"] == n          # every 2nd minus every 4th: as many again
    assert len(list(out.glob("images/**/*.jpg"))) == n == len(list(out.glob("labels/**/*.txt")))
