"""The streamed COCO file is byte for byte ``json.dumps(coco_dict(records))``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pop3d.export import coco_stream
from pop3d.export.coco import coco_dict, coco_names, write_coco
from pop3d.export.demo import write_demo_sequence
from pop3d.export.json_numbers import int_chars, round4_chars, rows_to_bytes
from pop3d.export.loading import load_sources
from pop3d.export.records import CropSettings, build_table
from pop3d.export.run import ExportOptions, run_export
from pop3d.export.select import SelectOptions, select


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    write_demo_sequence(root, n_frames=30, n_birds=3, videos=False)
    write_demo_sequence(root, n_frames=12, n_birds=1, videos=False, sequence=2, seed=5)
    return load_sources(root)


def _text(values, python):
    return [rows_to_bytes([c[None]]).decode() for c in round4_chars(values, python)]


def test_numbers_are_written_as_repr_writes_them():
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.uniform(-5, 4000, 5000), rng.uniform(-1e-3, 1e-3, 500),
                        np.round(rng.uniform(0, 3840, 500), 4), rng.uniform(0, 8e6, 500),
                        [0.0, -0.0, -0.00001, 0.00005, 0.00015, 12.34565, 2.5, 0.1, 1e-4,
                         3839.99995, 999999999.9999, 100.0]])
    assert _text(v, True) == [repr(round(float(x), 4)) for x in v]
    assert _text(v, False) == [repr(float(x)) for x in np.round(v, 4)]
    n = np.array([0, 7, 10, 99, 100, 9999, 10000, 10001, 99990000, 100000000, 123456789,
                  12345678901, -5, -120, -10000])
    assert [rows_to_bytes([c[None]]).decode() for c in int_chars(n)] == [str(x) for x in n]


@pytest.mark.parametrize("crop", [False, True])
def test_streamed_file_equals_json_dumps(sources, tmp_path, crop, monkeypatch):
    monkeypatch.setattr(coco_stream, "CHUNK", 7)           # many chunks, and their joins
    sel = select(sources, SelectOptions(crop=crop, split_by="frame", split_block=5,
                                        max_overlap=None))
    table = build_table(sel, CropSettings(margin=0.3, size=96))
    table.file_names = coco_names(table, "jpg")
    table.keypoints[0, 0] = [-0.00001, 12.34565]            # -0.0 and a near tie
    table.bbox[1] = [0.00005, 1.00015, 2.5, 3839.99995]
    species = sources[0].species
    paths = write_coco(table, species, tmp_path, sel.splits)
    records = table.records()
    assert paths[0].read_bytes() == json.dumps(coco_dict(records, species)).encode()
    for split, path in zip(sel.splits, paths[1:]):
        sub = [r for r in records if r.split == split]
        assert path.read_bytes() == json.dumps(coco_dict(sub, species)).encode()
    assert len(paths) == 1 + len(sel.splits) and len(sel.splits) > 1


def test_values_json_numbers_cannot_write_fall_back(sources, tmp_path, monkeypatch):
    monkeypatch.setattr(coco_stream, "CHUNK", 5)
    sel = select(sources, SelectOptions(max_overlap=None))
    table = build_table(sel)
    table.file_names = coco_names(table, "png")
    table.bbox[3, 2] = np.nan                               # json.dumps writes NaN
    table.bbox[9, 0] = 2e9                                  # beyond json_numbers' range
    species = sources[0].species
    path = write_coco(table, species, tmp_path, ["all"])[0]
    assert path.read_bytes() == json.dumps(coco_dict(table.records(), species)).encode()
    assert b"NaN" in path.read_bytes()


def test_export_names_and_index_match_the_records(sources, tmp_path):
    from pop3d.export.coco import coco_image_name

    opt = ExportOptions("coco", tmp_path / "c", SelectOptions(crop=True, max_overlap=None),
                        CropSettings(size=64), images=None)
    run_export(sources, opt, progress=False)
    data = json.loads((tmp_path / "c" / "annotations.json").read_text())
    sel = select(sources, opt.select)
    recs = build_table(sel, opt.crop).records()
    assert [im["file_name"] for im in data["images"]] == [coco_image_name(r, "jpg") for r in recs]
    rows = (tmp_path / "c" / "images.csv").read_text().splitlines()[1:]
    assert [r.split(",")[0] for r in rows] == [im["file_name"] for im in data["images"]]
    assert all(r.split(",")[5] == im["bird"] for r, im in zip(rows, data["images"]))


def test_sleap_io_reads_the_streamed_file(sources, tmp_path):
    import cv2
    import sleap_io as sio

    out = tmp_path / "coco"
    opt = ExportOptions("coco", out, SelectOptions(max_overlap=None), images=None)
    run_export(sources, opt, progress=False)
    data = json.loads((out / "annotations.json").read_text())
    for im in data["images"]:                   # sleap-io skips images it cannot find
        p = out / im["file_name"]
        p.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(p), np.zeros((8, 8, 3), np.uint8))
    labels = sio.load_coco(str(out / "annotations.json"))
    got = np.concatenate([np.stack([i.numpy() for i in lf.instances])
                          for lf in labels.labeled_frames])
    assert got.shape == (len(data["annotations"]), 9, 2)
    assert labels.skeletons[0].node_names == list(sources[0].keypoint_names)
    want = np.array([a["keypoints"] for a in data["annotations"]], dtype=float).reshape(-1, 9, 3)
    seen = want[..., 2] > 0                     # same order: images, then their annotations
    np.testing.assert_array_equal(np.isfinite(got[..., 0]), seen)
    np.testing.assert_allclose(got[seen], want[..., :2][seen], atol=1e-3)   # float32 in sleap-io
