"""read_sequence(tables="3d") and read_camera_table: parts of the full read, read alone
(the gap-fill task keeps the 3D only; the 3D-POP export writer reads the filtered 2D and the
boxes one camera at a time)."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.cli import main
from pop3d.io.dataset import read_camera_table, read_sequence, write_sequence


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """A synthetic sequence whose filtered 2D differs from its Keypoint2D in camera 2."""
    root = tmp_path_factory.mktemp("camera-tables")
    assert main(["synth", str(root), "--birds", "2", "--seconds", "2", "--no-video",
                 "--resolution", "960x540", "--no-progress"]) == 0
    path = next(root.glob("Pigeon*/Sequence*"))
    seq = read_sequence(path)
    seq.points2d_filtered = seq.points2d.copy()
    seq.points2d_filtered[1, ::3] = np.nan                      # the GESD filter dropped some rows
    write_sequence(seq, path)
    return path


def test_3d_only_matches_the_full_read(sequence):
    full, lean = read_sequence(sequence), read_sequence(sequence, tables="3d")
    assert lean.frame_counts == full.frame_counts and lean.birds == full.birds
    assert lean.n_frames == full.n_frames and np.isfinite(full.points3d).any()
    np.testing.assert_array_equal(lean.points3d, full.points3d)
    assert lean.points3d.flags.writeable
    assert np.isnan(lean.points2d).all() and lean.points2d_filtered is None and np.isnan(lean.bbox).all()


def test_camera_table_is_the_full_reads_camera(sequence):
    full, lean = read_sequence(sequence), read_sequence(sequence, tables="points")
    for c in range(len(full.cameras)):
        np.testing.assert_array_equal(read_camera_table(lean, "bbox", c), full.bbox[c])
        np.testing.assert_array_equal(read_camera_table(lean, "keypoint2d_filtered", c),
                                      full.points2d_filtered[c])
    assert not np.array_equal(full.points2d_filtered[1], full.points2d[1], equal_nan=True)
    next(sequence.glob("Annotation/*-Cam1-BBox.csv")).unlink()
    assert read_camera_table(lean, "bbox", 0) is None
