"""Why sleap-io's DeepLabCut and COCO readers return 0 frames on an export made with ``--no-images``.

Both are image-dataset formats and sleap-io builds its videos from the image files it finds:

- ``sleap_io.load_dlc`` makes one image-sequence video per ``labeled-data/<video>/`` folder
  from the rows whose image exists (the path of the row label, relative to the CSV, its
  folder or the one above) and silently drops every other row (sleap-io 0.9.5,
  ``sleap_io/io/dlc.py``: "Only create video if we found actual images", "Skip if we
  don't have a video for this frame");
- ``sleap_io.load_coco`` skips images missing under ``dataset_root`` with their
  annotations, with a ``UserWarning`` naming the first missing file.

pop3d's files are complete either way (pandas reads every row; the COCO JSON lists every
image and annotation): with the images cut, sleap-io reads every frame and keypoint.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest

from pop3d.cli import main

sio = pytest.importorskip("sleap_io")


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    from pop3d.synth import run_synthesis

    base = tmp_path_factory.mktemp("peerimg")
    run_synthesis(base / "root", birds=2, seconds=1.0, seed=3, resolution=(640, 360), video=True,
                  progress=False, sequence=1)
    out = {}
    for fmt in ("dlc", "coco"):
        for images in (True, False):
            d = base / f"{fmt}-{'images' if images else 'none'}"
            args = ["export", str(base / "root"), "--format", fmt, "--out", str(d), "--every", "10"]
            assert main(args + ([] if images else ["--no-images"])) == 0
            out[fmt, images] = d
    return out


def _dlc_csv(d):
    return sorted(d.glob("labeled-data/*Cam1/CollectedData_*.csv"))[0]


def test_sleap_io_dlc_reader_drops_rows_without_their_image(exports):
    for images in (True, False):
        csv = _dlc_csv(exports["dlc", images])
        rows = pd.read_csv(csv, header=[0, 1, 2, 3], index_col=[0, 1, 2])
        assert len(rows) == 4 and rows.notna().to_numpy().any()       # pop3d's file is complete
        labels = sio.load_dlc(str(csv))
        assert len(labels.labeled_frames) == (4 if images else 0)
    labels = sio.load_dlc(str(_dlc_csv(exports["dlc", True])))
    rows = pd.read_csv(_dlc_csv(exports["dlc", True]), header=[0, 1, 2, 3], index_col=[0, 1, 2])
    scorer = rows.columns.get_level_values(0)[0]
    first = labels.labeled_frames[0]
    for inst in first.instances:                                       # sleap-io's numbers are pop3d's
        name = inst.track.name
        for node, (x, y) in zip(labels.skeletons[0].node_names, inst.numpy()):
            want = rows.iloc[0][(scorer, name, node, "x")], rows.iloc[0][(scorer, name, node, "y")]
            np.testing.assert_allclose([x, y], want, atol=1e-4, equal_nan=True)


def test_sleap_io_coco_reader_skips_missing_images_with_a_warning(exports):
    for images in (True, False):
        path = exports["coco", images] / "annotations.json"
        doc = json.loads(path.read_text())
        assert len(doc["images"]) == 16 and len(doc["annotations"]) == 32
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            labels = sio.load_coco(str(path))
        assert len(labels.labeled_frames) == (16 if images else 0)
        assert sum(len(lf.instances) for lf in labels.labeled_frames) == (32 if images else 0)
        missing = [w for w in caught if "were not found" in str(w.message)]
        assert bool(missing) == (not images)
