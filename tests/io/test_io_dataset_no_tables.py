"""read_sequence(tables="none"): frame counts from line counts, no table values, same calibration."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.cli import main
from pop3d.io.csvtable import table_extent
from pop3d.io.dataset import read_sequence
from pop3d.io.layout import sequence_files


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("none")
    assert main(["synth", str(root), "--birds", "2", "--seconds", "2", "--no-video",
                 "--resolution", "960x540", "--no-progress"]) == 0
    return next(root.glob("Pigeon*/Sequence*"))


def test_no_tables_gives_the_same_frames_birds_and_cameras(sequence):
    full, lean = read_sequence(sequence, tables="2d"), read_sequence(sequence, tables="none")
    assert lean.frame_counts == full.frame_counts and lean.n_frames == full.n_frames
    assert lean.birds == full.birds and lean.camera_names == full.camera_names
    for a, b in zip(lean.cameras, full.cameras):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.tvec, b.tvec)
    for a, b in zip(lean.sync, full.sync):
        np.testing.assert_array_equal(a.mocap_frames, b.mocap_frames)
    assert lean.points2d.shape == full.points2d.shape and np.isnan(lean.points2d).all()
    assert lean.points3d.shape == full.points3d.shape and lean.bbox.shape == full.bbox.shape
    assert not lean.points2d.flags.writeable and lean.points2d.strides == (0,) * 5  # no memory


def _cam1_2d(sequence):
    return sequence_files(sequence, sequence.name, "Cam1")["keypoint2d"]


def test_extent_counts_rows_and_reads_the_last_frame(sequence):
    path = _cam1_2d(sequence)
    rows, last, cols = table_extent(path)
    text = path.read_text().splitlines()
    assert rows == len(text) - 1 and last == rows - 1
    assert cols == text[0].split(",")[2:]


def test_a_table_that_is_not_plain_is_read_in_full(sequence, tmp_path):
    import shutil

    copy = tmp_path / sequence.parent.name / sequence.name
    shutil.copytree(sequence, copy)
    path = _cam1_2d(copy)
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-2] + [lines[-1]]))  # one row dropped: last frame != rows - 1
    assert table_extent(path) is None
    lean = read_sequence(copy, tables="none")
    full = read_sequence(copy, tables="2d")
    assert lean.frame_counts == full.frame_counts and lean.frame_counts[0] == len(lines) - 2
    assert lean.n_frames == full.n_frames
    path.write_text("".join(lines[:3]) + '"bad",' + lines[3])
    assert table_extent(path) is None
    with pytest.raises(Exception, match="line"):
        read_sequence(copy, tables="none")
