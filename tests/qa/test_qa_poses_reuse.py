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


def test_reused_poses_parse_only_the_used_rows_with_the_same_quality(sequence, monkeypatch):
    seq = read_sequence(sequence, tables="none")
    asked = []
    real = pf.read_raw_tracking

    def spy(path, rate=100.0, rows=None):
        asked.append(None if rows is None else len(rows))
        return real(path, rate, rows=rows)

    monkeypatch.setattr(pf, "read_raw_tracking", spy)
    for rows in ("round", "bracket"):
        asked.clear()
        reused = load_mocap_quality(seq, rows=rows, ws=Workspace(seq.path))
        n_rows = len(real(pf.raw_tracking_path(seq.path)).frames)
        assert len(asked) == 1 and asked[0] is not None and asked[0] < n_rows
        fitted = load_mocap_quality(seq, rows=rows)
        np.testing.assert_array_equal(reused.deviation, fitted.deviation)
        np.testing.assert_array_equal(reused.residual, fitted.residual)
        np.testing.assert_array_equal(reused.mocap_rows, fitted.mocap_rows)
