"""Session.open(background=True): the tables read on a worker thread, laid in on the owner's thread."""

import threading

import numpy as np
import pytest

from pop3d.cli import main
from pop3d.errors import FormatError
from pop3d.io.csvtable import read_table
from pop3d.state.session import Session
from pop3d.state.table_loader import HEAD_ROWS


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("bg")
    assert main(["synth", str(root), "--birds", "2", "--seconds", "5", "--no-video",
                 "--resolution", "960x540", "--no-progress"]) == 0
    return next(root.glob("Pigeon*/Sequence*"))


class Gate:
    """``read_table`` whose full reads wait until :meth:`open`; first-row reads pass."""

    def __init__(self, opened=False):
        self.event = threading.Event()
        if opened:
            self.event.set()
        self.full = 0

    def open(self):
        self.event.set()

    def __call__(self, path, max_rows=None):
        if max_rows is None:
            assert self.event.wait(60)
            self.full += 1
        return read_table(path, max_rows=max_rows)


def _land_all(session):
    assert session.loader.wait(120)
    return session.land_tables()


def test_background_open_ends_with_what_a_full_open_reads(sequence):
    full = Session.open(sequence)
    gate = Gate()
    s = Session.open(sequence, background=True, reader=gate)
    assert s.n_frames == full.n_frames and s.birds == full.birds
    assert not s.loading.finished and s.sequence.points2d_filtered is None
    head = slice(0, HEAD_ROWS)
    np.testing.assert_array_equal(s.points2d[:, head], full.points2d[:, head])  # the first rows, at once
    np.testing.assert_array_equal(s.bbox[:, head], full.bbox[:, head])
    assert np.isnan(s.points2d[:, HEAD_ROWS:]).all() and np.isnan(s.points3d[HEAD_ROWS:]).all()
    seen = []
    s.tables_changed.connect(seen.append)
    gate.open()
    state = _land_all(s)
    assert state.finished and not state.error and state.done == state.total == 2 * s.n_cameras + 1
    for name in ("points3d", "points2d", "bbox"):
        np.testing.assert_array_equal(getattr(s, name), getattr(full, name))
    assert s.sequence.points2d_filtered is None  # not drawn, not read (the steps read the files)
    assert s._gaps is not None  # derived on the loader's thread, not recomputed on the owner's
    np.testing.assert_array_equal(s.gaps(), full.gaps())
    for a, b in zip(s.body_axes(HEAD_ROWS + 3), full.body_axes(HEAD_ROWS + 3)):
        np.testing.assert_array_equal(a, b)
    assert sorted(s.sequence.problems) == sorted(p for p in full.sequence.problems if "Filtered" not in p)
    assert seen and seen[-1] == state


def test_edits_made_while_loading_are_kept(sequence):
    full = Session.open(sequence)
    gate = Gate()
    s = Session.open(sequence, background=True, reader=gate)
    f = HEAD_ROWS + 5
    p3 = np.full(s.points3d.shape[2:], 5.0)
    p2 = np.full((s.n_cameras,) + s.points2d.shape[3:], 9.0)
    s.set_bird_points(f, 1, p3, p2)
    where = np.zeros(s.points3d.shape[:3], bool)
    where[f + 1, 0, :3] = True
    s.fill_points(where, np.full(s.points3d.shape, 1.0))
    gate.open()
    _land_all(s)
    np.testing.assert_array_equal(s.points3d[f, 1], p3)
    np.testing.assert_array_equal(s.points2d[:, f, 1], p2)
    np.testing.assert_array_equal(s.points3d[f, 0], full.points3d[f, 0])  # the other bird landed
    assert (s.points3d[f + 1, 0, :3] == 1.0).all()
    np.testing.assert_array_equal(s.bbox[:, f], full.bbox[:, f])  # boxes were not edited: they land
    np.testing.assert_array_equal(s.points3d[f + 2:], full.points3d[f + 2:])


def test_cancel_stops_after_the_tables_being_read(sequence):
    gate = Gate()
    s = Session.open(sequence, background=True, reader=gate, workers=1)
    s.cancel_loading()
    gate.open()
    state = _land_all(s)
    assert state.finished and state.cancelled and 0 <= state.done < state.total
    assert gate.full <= 1
    assert state.done == gate.full  # the table being read when Cancel came still lands
    assert any("tables not loaded (cancelled" in p and "BBox" in p for p in s.sequence.problems)


def test_a_bad_table_fails_the_load_naming_file_and_line(sequence, tmp_path):
    import shutil

    root = tmp_path / "seq"
    shutil.copytree(sequence.parent.parent, root)
    seq = next(root.glob("Pigeon*/Sequence*"))
    k3 = next((seq / "Annotation").glob("*-Cam1-Keypoint3D.csv"))
    lines = k3.read_text().splitlines(keepends=True)
    lines[120] = lines[120].replace(",", ",x", 3)
    k3.write_text("".join(lines))
    with pytest.raises(FormatError, match="line 121"):
        Session.open(seq)
    s = Session.open(seq, background=True)
    state = _land_all(s)
    assert state.finished and k3.name in state.error and "line 121" in state.error
    assert any(k3.name in p and "line 121" in p for p in s.sequence.problems)


def test_with_propagated_results_only_the_tables_they_lack_are_read(sequence, tmp_path):
    """After ``pop3d run`` the views draw the propagated points: the published 2D/3D are not read."""
    ws = tmp_path / "ws"
    assert main(["annotate-sim", str(sequence), "--workspace", str(ws), "--frames", "8", "--noise-px", "1"]) == 0
    assert main(["run", str(sequence), "--workspace", str(ws), "--no-csv"]) == 0
    full = Session.open(sequence, workspace=ws)
    s = Session.open(sequence, workspace=ws, background=True)
    read = {j.kind for j in s.loader.jobs}
    assert "keypoint3d" not in read and "keypoint2d" not in read
    assert read == (set() if full.bbox is not full.sequence.bbox else {"bbox"})
    _land_all(s)
    for name in ("points3d", "points2d", "bbox"):
        np.testing.assert_array_equal(getattr(s, name), getattr(full, name))
    assert s.sequence.points3d is not s.points3d and np.isnan(s.sequence.points3d).all()
