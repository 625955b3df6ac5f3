"""pop3d qa reuses pop3d run's poses file when it was fitted from the current mo-cap files."""

from __future__ import annotations

import os

import numpy as np
import pytest

from pop3d.cli import main
from pop3d.io import pipeline_files as pf
from pop3d.io.dataset import read_sequence
from pop3d.pipeline import poses as poses_module
from pop3d.qa.mocapqa import load_mocap_quality
from pop3d.workspace import Workspace


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("reuse")
    assert main(["synth", str(root), "--birds", "2", "--seconds", "6", "--no-video",
                 "--resolution", "960x540", "--no-progress"]) == 0
    seq = next(root.glob("Pigeon*/Sequence*"))
    assert main(["annotate-sim", str(seq), "--frames", "8", "--noise-px", "1"]) == 0
    assert main(["run", str(seq)]) == 0
    return seq


@pytest.fixture
def fits(monkeypatch):
    calls = []
    real = poses_module.fit_poses

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(poses_module, "fit_poses", counting)
    return calls


def test_run_poses_are_reused_and_give_the_same_quality(sequence, fits):
    seq = read_sequence(sequence, tables="none")
    ws = Workspace(seq.path)
    reused = load_mocap_quality(seq, ws=ws)
    assert fits == []
    fitted = load_mocap_quality(seq)
    assert fits == [1]
    np.testing.assert_array_equal(reused.residual, fitted.residual)
    np.testing.assert_array_equal(reused.deviation, fitted.deviation)
    assert reused.problems == fitted.problems
    assert str(ws.poses_path) not in ws.reads  # a cache of the raw tracking + templates, not an input


def test_poses_older_than_a_template_are_fitted_again(sequence, fits):
    seq = read_sequence(sequence, tables="none")
    ws = Workspace(seq.path)
    mp = pf.marker_template_path(seq.path, seq.birds[0])
    later = ws.poses_path.stat().st_mtime_ns + 10**9
    os.utime(mp, ns=(later, later))
    try:
        load_mocap_quality(seq, ws=ws)
        assert fits == [1]
    finally:
        os.utime(ws.poses_path, ns=(later + 10**9, later + 10**9))


def test_poses_of_other_birds_are_not_reused(sequence, fits, tmp_path):
    seq = read_sequence(sequence, tables="none")
    ws = Workspace(seq.path)
    poses = ws.read_poses()
    poses.birds = list(reversed(poses.birds))
    other = Workspace(seq.path, tmp_path / "ws")
    other.write_poses(poses)
    load_mocap_quality(seq, ws=other)
    assert fits == [1]


def _spy_reads(monkeypatch) -> list:
    """The ``rows`` argument's length (None: the whole file) of every raw tracking read."""
    asked = []
    real = pf.read_raw_tracking

    def spy(path, rate=100.0, rows=None):
        asked.append(None if rows is None else len(rows))
        return real(path, rate, rows=rows)

    monkeypatch.setattr(pf, "read_raw_tracking", spy)
    return asked


def test_run_poses_carry_the_marker_distances_so_no_marker_is_read(sequence, monkeypatch):
    seq = read_sequence(sequence, tables="none")
    assert Workspace(seq.path).read_pose_fits().deviation is not None
    asked = _spy_reads(monkeypatch)
    for rows in ("round", "bracket"):
        asked.clear()
        reused = load_mocap_quality(seq, rows=rows, ws=Workspace(seq.path))
        assert asked == []
        fitted = load_mocap_quality(seq, rows=rows)
        assert asked == [None]
        np.testing.assert_array_equal(reused.deviation, fitted.deviation)
        np.testing.assert_array_equal(reused.residual, fitted.residual)
        np.testing.assert_array_equal(reused.mocap_rows, fitted.mocap_rows)
        assert reused.inputs == fitted.inputs


def test_poses_written_without_marker_distances_parse_only_the_used_rows(sequence, monkeypatch, tmp_path):
    seq = read_sequence(sequence, tables="none")
    poses = Workspace(seq.path).read_poses()
    poses.deviation = None  # as pop3d run wrote them before the distances were kept
    older = Workspace(seq.path, tmp_path / "ws")
    older.write_poses(poses)
    newest = max(p.stat().st_mtime_ns for p in [pf.raw_tracking_path(seq.path)]
                 + [pf.marker_template_path(seq.path, b) for b in seq.birds])
    os.utime(older.poses_path, ns=(newest + 10**9, newest + 10**9))  # fitted after the inputs changed
    assert older.read_pose_fits().deviation is None
    asked = _spy_reads(monkeypatch)
    n_rows = len(pf.read_raw_tracking(pf.raw_tracking_path(seq.path)).frames)
    for rows in ("round", "bracket"):
        asked.clear()
        measured = load_mocap_quality(seq, rows=rows, ws=older)
        assert len(asked) == 1 and asked[0] is not None and asked[0] < n_rows
        kept = load_mocap_quality(seq, rows=rows, ws=Workspace(seq.path))
        np.testing.assert_array_equal(measured.deviation, kept.deviation)
        np.testing.assert_array_equal(measured.residual, kept.residual)
        np.testing.assert_array_equal(measured.mocap_rows, kept.mocap_rows)


def test_a_poses_file_with_a_misshapen_deviation_is_refused_naming_it(sequence, tmp_path):
    from pop3d.errors import FormatError

    seq = read_sequence(sequence, tables="none")
    poses = Workspace(seq.path).read_poses()
    poses.deviation = poses.deviation[:, :1]
    bad = Workspace(seq.path, tmp_path / "ws")
    bad.write_poses(poses)
    with pytest.raises(FormatError, match=r"poses\.npz.*deviation has shape"):
        bad.read_pose_fits()
