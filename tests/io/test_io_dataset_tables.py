"""read_sequence(tables="2d"): only the Keypoint2D tables, same frame count, calibration and 2D."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.cli import main
from pop3d.io.dataset import read_sequence


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("lazy")
    assert main(["synth", str(root), "--birds", "2", "--seconds", "2", "--no-video",
                 "--resolution", "960x540", "--no-progress"]) == 0
    return next(root.glob("Pigeon*/Sequence*"))


def test_2d_only_matches_the_full_read(sequence):
    full, lean = read_sequence(sequence), read_sequence(sequence, tables="2d")
    assert lean.frame_counts == full.frame_counts and lean.n_frames == full.n_frames
    assert lean.birds == full.birds and lean.camera_names == full.camera_names
    np.testing.assert_array_equal(lean.points2d, full.points2d)
    assert [c.name for c in lean.cameras] == [c.name for c in full.cameras]
    for a, b in zip(lean.cameras, full.cameras):
        np.testing.assert_array_equal(a.K, b.K)
    for a, b in zip(lean.sync, full.sync):
        np.testing.assert_array_equal(a.video_frames, b.video_frames)
    assert np.isfinite(full.points3d).any() and np.isnan(lean.points3d).all()
    assert lean.points3d.shape == full.points3d.shape and lean.points2d_filtered is None


def test_unknown_tables_choice_is_refused(sequence):
    with pytest.raises(ValueError, match="tables"):
        read_sequence(sequence, tables="boxes")
