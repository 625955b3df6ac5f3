"""The 3D-POP layout of the published points is written one camera at a time: the filtered 2D
and the boxes come from the sequence's published files at write time (the sequence is read
with its 2D and 3D only), the unselected rows are empty and ``--exclude-uncertain`` blanks
those keypoints in every table but the boxes -- what the full read of the source gives."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.export.demo import write_demo_sequence
from pop3d.export.loading import load_sources
from pop3d.export.run import ExportOptions, run_export
from pop3d.export.select import SelectOptions
from pop3d.io.dataset import read_sequence, write_sequence


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A demo root whose Keypoint2DFiltered differs from its Keypoint2D in camera 2."""
    r = tmp_path_factory.mktemp("layout") / "root"
    path = write_demo_sequence(r, n_frames=24, n_birds=2, videos=False)
    seq = read_sequence(path)
    seq.points2d_filtered = seq.points2d.copy()
    seq.points2d_filtered[1, 1::2, 0] += 0.5                       # the filter moved bird 0 in odd frames
    write_sequence(seq, path)
    return r


def _export(root, out, **select):
    src = load_sources(root, keep_sequence=True)
    assert src[0].layout_on_disk and src[0].sequence.points2d_filtered is None
    opt = ExportOptions("3dpop", out, SelectOptions(every=3, split_by="frame", split_block=6, max_overlap=None,
                                                      **select), images=None)
    run_export(src, opt, progress=False)
    return read_sequence(next(out.glob("Pigeon*/Sequence*")))


def test_filtered_2d_and_boxes_of_the_selected_rows(root, tmp_path):
    full = read_sequence(next(root.glob("Pigeon*/Sequence*")))
    back = _export(root, tmp_path / "out")
    kept = np.isfinite(back.points3d).any(axis=(1, 2, 3))
    assert kept.any() and not kept.all() and (np.flatnonzero(kept) % 3 == 0).all()
    for name in ("points3d", "points2d", "points2d_filtered", "bbox"):
        a, b = getattr(full, name), getattr(back, name)
        axis = 0 if name == "points3d" else 1
        np.testing.assert_array_equal(np.compress(kept, b, axis), np.compress(kept, a, axis))
        assert np.isnan(np.compress(~kept, b, axis)).all()
    assert not np.array_equal(back.points2d_filtered, back.points2d, equal_nan=True)
    splits = sorted(p.parent.name for p in (tmp_path / "out").rglob("TrainingSplit/*/*-Cam2-BBox.csv"))
    assert len(splits) >= 2


def test_uncertain_keypoints_blanked_everywhere_but_the_boxes(root, tmp_path):
    seq_dir = next(root.glob("Pigeon*/Sequence*"))
    full = read_sequence(seq_dir)
    status = seq_dir / "POP3DAP_Data" / "Data" / f"{seq_dir.name}.template_status.csv"
    status.parent.mkdir(parents=True, exist_ok=True)
    status.write_text("bird,keypoint,status,uncertainty_mm,n_views,reason\n"
                      f"{full.birds[0]},hd_beak,uncertain,4.2,6,over 3 mm\n")
    try:
        back = _export(root, tmp_path / "out", exclude_uncertain=True)
    finally:
        status.unlink()
    p = full.point_names.index("hd_beak")
    kept = np.isfinite(back.points3d).any(axis=(1, 2, 3))
    assert np.isnan(back.points3d[:, 0, p]).all() and np.isnan(back.points2d_filtered[:, :, 0, p]).all()
    assert np.isnan(back.points2d[:, :, 0, p]).all()
    np.testing.assert_array_equal(back.points2d_filtered[:, kept, 1], full.points2d_filtered[:, kept, 1])
    np.testing.assert_array_equal(back.bbox[:, kept], full.bbox[:, kept])
