"""read_sequence(tables="points"): the Keypoint2D and Keypoint3D tables, no boxes, no filtered 2D
(what an export of the published points reads), and an export that reads it gives the same files."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.cli import main
from pop3d.io.dataset import read_sequence


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("points")
    assert main(["synth", str(root), "--birds", "2", "--seconds", "2", "--no-video",
                 "--resolution", "960x540", "--no-progress"]) == 0
    return next(root.glob("Pigeon*/Sequence*"))


def test_points_match_the_full_read(sequence):
    full, lean = read_sequence(sequence), read_sequence(sequence, tables="points")
    assert lean.frame_counts == full.frame_counts and lean.birds == full.birds
    np.testing.assert_array_equal(lean.points2d, full.points2d)
    np.testing.assert_array_equal(lean.points3d, full.points3d)
    assert np.isfinite(full.points3d).any() and np.isfinite(full.bbox).any()
    assert lean.points2d_filtered is None and full.points2d_filtered is not None
    assert np.isnan(lean.bbox).all() and lean.bbox.shape == full.bbox.shape


def test_export_of_published_points_reads_no_boxes(sequence, monkeypatch):
    """Without a propagation, an export reads the 2D and 3D only; a kept sequence (the 3D-POP
    layout writes the boxes and the filtered 2D too) leaves those to the writer, one camera at a time."""
    import pop3d
    from pop3d.export.loading import load_source

    asked = []
    real = pop3d.read_sequence
    monkeypatch.setattr(pop3d, "read_sequence", lambda *a, **k: asked.append(k["tables"]) or real(*a, **k))
    empty = sequence.parent / "empty-workspace"
    lean = load_source(sequence, workspace=empty, keep_sequence=False)
    kept = load_source(sequence, workspace=empty, keep_sequence=True)
    assert asked == ["points", "points"]
    np.testing.assert_array_equal(lean.points2d, kept.points2d)
    np.testing.assert_array_equal(lean.points3d, kept.points3d)
    assert lean.sequence is None and kept.sequence.points2d_filtered is None
    assert kept.layout_on_disk and not lean.layout_on_disk
