"""Export refuses a video whose size differs from its calibration (or rescales on request),
writes only inside the export folder, and ``pop3d.read_dataset`` lists a root."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pop3d
from pop3d.cli import main
from pop3d.errors import FormatError, Pop3dError
from pop3d.export.demo import demo_source, write_demo_sequence
from pop3d.export.loading import load_source
from pop3d.export.records import build_records
from pop3d.export.run import ExportOptions, _safe_name, run_export
from pop3d.export.select import SelectOptions, select
from pop3d.io.calibration import read_sidecar, write_sidecar

pytestmark = pytest.mark.video


@pytest.fixture()
def seq_dir(tmp_path):
    return write_demo_sequence(tmp_path / "ds", n_frames=8, n_birds=1)     # 480x270 videos


def _claim_calibration_size(seq_dir, size):
    sizes = read_sidecar(seq_dir)["image_size"]
    write_sidecar(seq_dir, {"image_size": {c: list(size) for c in sizes}})


def test_video_smaller_than_its_calibration_is_refused(seq_dir, tmp_path, capsys):
    _claim_calibration_size(seq_dir, (960, 540))
    rc = main(["export", str(seq_dir), "--format", "coco", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "video is 480x270 px but the calibration" in err and "960x540" in err
    assert "--rescale-to-video" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
    # labels only: no images are cut, nothing to mismatch
    assert main(["export", str(seq_dir), "--format", "coco", "--out", str(tmp_path / "l"),
                 "--no-images"]) == 0


def test_rescale_to_video_scales_keypoints_and_says_so(seq_dir, tmp_path, capsys):
    _claim_calibration_size(seq_dir, (960, 540))
    src = load_source(seq_dir)
    assert tuple(src.image_sizes[0]) == (960, 540)
    rc = main(["export", str(seq_dir), "--format", "coco", "--out", str(tmp_path / "o"),
               "--rescale-to-video", "--json", "--max-overlap", "-1", "--keep-partial"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0 and any("rescaled from the 960x540" in n for n in summary["rescaled"])
    data = json.loads((tmp_path / "o" / "annotations.json").read_text())
    assert {(im["width"], im["height"]) for im in data["images"]} == {(480, 270)}
    im = {i["id"]: i for i in data["images"]}
    for a in data["annotations"][:5]:
        rec = im[a["image_id"]]
        c = src.camera_names.index(rec["camera"])
        truth = src.points2d[c, src.frame_row([rec["frame"]])[0], 0]
        trip = np.asarray(a["keypoints"]).reshape(-1, 3)
        ok = trip[:, 2] > 0
        np.testing.assert_allclose(trip[ok, :2], (truth[ok] + 0.5) * 0.5 - 0.5, atol=1e-3)


def test_unsafe_names_never_become_paths(tmp_path):
    src = demo_source(4, 1, birds=("../../../../x",))
    sel = select([src], SelectOptions(max_overlap=None, exclude_partial=False, crop=True))
    rec = build_records(sel)[0]
    with pytest.raises(FormatError, match="bird name"):
        _safe_name(tmp_path, rec, f"images/{rec.instances[0].bird}.jpg")
    with pytest.raises(Pop3dError, match="outside"):
        _safe_name(tmp_path, build_records(select([demo_source(4, 1)], SelectOptions(
            max_overlap=None, exclude_partial=False, crop=True)))[0], "../escape.jpg")
    opt = ExportOptions("coco", tmp_path / "out", SelectOptions(max_overlap=None, crop=True,
                                                                exclude_partial=False),
                        images=None)
    with pytest.raises(FormatError, match="bird name"):
        run_export([src], opt, progress=False)
    assert not list(tmp_path.parent.glob("x"))


def test_read_dataset_lists_metadata_and_sequences(tmp_path):
    write_demo_sequence(tmp_path, n_frames=4, n_birds=2, videos=False)
    write_demo_sequence(tmp_path, n_frames=4, n_birds=1, videos=False, sequence=2)
    ds = pop3d.read_dataset(tmp_path)
    assert [s.name for s in ds.sequences] == ["Sequence1_n02_01072022", "Sequence2_n01_01072022"]
    assert ds.paths == [s.path for s in ds.sequences] and not ds.missing
    assert ds.sequences[0].birds == ["450_0107", "451_0107"]
    assert ds.sequences[0].metadata["Date"] == "01072022"
    pop3d.read_sequence(ds.paths[1])
    (tmp_path / "Pigeon01" / "Sequence2_n01_01072022").rename(tmp_path / "gone")
    assert [s.name for s in pop3d.read_dataset(tmp_path).missing] == ["Sequence2_n01_01072022"]
    with pytest.raises(Pop3dError, match="not a folder"):
        pop3d.read_dataset(tmp_path / "nope")


def test_off_centre_principal_point_gives_an_unrecorded_mismatch_away(seq_dir):
    from pop3d.export.resolution import match_video_sizes

    src = load_source(seq_dir)
    assert match_video_sizes([src])[1] == []
    src.cameras[1].K[0, 2] = 2 * src.cameras[1].K[0, 2] + 0.5     # calibrated at twice the width
    with pytest.raises(Pop3dError, match="Cam2.*principal point"):
        match_video_sizes([src])


def test_a_tampered_manifest_or_journal_deletes_nothing_outside(tmp_path):
    from pop3d.export.images import JOURNAL

    out = tmp_path / "exp"
    (out / JOURNAL).parent.mkdir(parents=True)
    victims = [tmp_path / "victim.txt", tmp_path / "victim.jpg"]
    for v in victims:
        v.write_text("keep me")
    (out / "manifest.json").write_text(json.dumps({"outputs": [{"path": "../victim.txt"}]}))
    (out / JOURNAL).write_text("0123456789abcdef ../victim.jpg\n")
    opt = ExportOptions("coco", out, SelectOptions(max_overlap=None, exclude_partial=False),
                        images=None)
    run_export([demo_source(4, 1)], opt, progress=False)
    assert all(v.read_text() == "keep me" for v in victims)
    assert (out / "annotations.json").exists()


def test_unsafe_sequence_or_camera_names_are_refused_for_label_formats(tmp_path):
    src = demo_source(4, 1, name="../Sequence1_n01_01072022")
    opt = ExportOptions("lift3d", tmp_path / "o", SelectOptions(max_overlap=None,
                                                                exclude_partial=False))
    with pytest.raises(FormatError, match="sequence name"):
        run_export([src], opt, progress=False)
