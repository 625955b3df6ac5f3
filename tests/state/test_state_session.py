"""Session: arrays, flags table, timeline lanes, gaps, body axes, selection."""

import numpy as np
import pytest

from pop3d.synth.builder import walking_sequence
from pop3d.errors import FormatError
from pop3d.state.session import Flags, Session, read_flags_table
from pop3d.workspace import Workspace


def test_lanes_show_flags_and_gaps(fake_session):
    lanes = fake_session.lanes()
    assert lanes.masks.shape == (2 * 4, 60)  # per bird: flags, gaps, annotated, verdicts
    i = lanes.names.index("100_0107 flags")
    assert np.flatnonzero(lanes.masks[i]).tolist() == [5, 6, 45]
    j = lanes.names.index("101_0107 gaps")
    assert np.flatnonzero(lanes.masks[j]).tolist() == [10, 11, 12, 13, 14]
    assert not lanes.masks[lanes.names.index("100_0107 gaps")].any()


def test_expanded_lanes_split_by_reason(fake_session):
    lanes = fake_session.lanes(expanded=True)
    k = lanes.kind.index("flags:gesd")
    assert lanes.bird[k] == 0
    assert np.flatnonzero(lanes.masks[k]).tolist() == [45]
    k1 = [i for i, (b, kind) in enumerate(zip(lanes.bird, lanes.kind)) if b == 1 and kind == "flags:gesd"]
    assert np.flatnonzero(lanes.masks[k1[0]]).tolist() == [30, 31]


def test_flag_frames_and_next(fake_session):
    assert fake_session.flag_frames.tolist() == [5, 6, 30, 31, 45]
    fake_session.playhead.frame = 7
    assert fake_session.playhead.next_in(fake_session.flag_frames) == 30


def test_gaps_per_body(fake_session):
    g = fake_session.gaps()
    assert g.shape == (60, 2, 2)
    assert g[10:15, 1, 1].all() and not g[10:15, 1, 0].any()
    assert g.sum() == 5


def test_select_bird_signal(fake_session):
    seen = []
    fake_session.selection_changed.connect(seen.append)
    fake_session.select_bird(1)
    fake_session.select_bird(1)
    fake_session.select_bird(None)
    assert seen == [1, None]
    with pytest.raises(IndexError):
        fake_session.select_bird(5)


def test_body_axes_follow_rotation():
    seq = walking_sequence(n_frames=40, n_birds=1)
    s = Session(seq)
    o0, r0 = s.body_axes(0)
    o1, r1 = s.body_axes(30)
    assert np.allclose(r0[0, 0], np.eye(3), atol=1e-9)
    # the fake bird turns at 0.8 rad/s about z: after 1 s its axes turned by 0.8 rad
    ang = np.arctan2(r1[0, 0, 1, 0], r1[0, 0, 0, 0])
    assert ang == pytest.approx(0.8, abs=1e-6)
    idx = seq.species.body_marker_index(0)
    assert np.allclose(o1[0, 0], seq.points3d[30, 0, idx].mean(axis=0))


def test_body_axes_nan_in_gap(fake_sequence):
    s = Session(fake_sequence)
    o, r = s.body_axes(12)
    assert np.isnan(o[1, 1]).all() and np.isnan(r[1, 1]).all()
    assert np.isfinite(o[1, 0]).all()


def test_read_flags_table(tmp_path, fake_sequence):
    p = tmp_path / "flags.csv"
    p.write_text("frame,bird,body_part,reason,score\n3,101_0107,hd,gesd,4.5\n7,100_0107,,speed,\n")
    fl = read_flags_table(p, fake_sequence.birds, fake_sequence.species)
    assert fl.frame.tolist() == [3, 7]
    assert fl.bird.tolist() == [1, 0]
    assert fl.body.tolist() == [1, -1]
    assert fl.reason.tolist() == ["gesd", "speed"]
    assert fl.score[0] == 4.5 and np.isnan(fl.score[1])


@pytest.mark.parametrize("text, where", [
    ("frame,bird,body_part,reason\n3,999_0107,hd,x\n", "line 2, column 'bird'"),
    ("frame,bird,body_part,reason\n3,100_0107,wing,x\n", "column 'body_part'"),
    ("frame,bird,body_part,reason\n3,100_0107,hd,x\nx,100_0107,hd,x\n", "line 3, column 'frame'"),
    ("frame,bird,reason\n3,100_0107,x\n", "missing column 'body_part'"),
])
def test_read_flags_table_errors(tmp_path, fake_sequence, text, where):
    p = tmp_path / "flags.csv"
    p.write_text(text)
    with pytest.raises(FormatError, match=where.replace("(", r"\(")):
        read_flags_table(p, fake_sequence.birds, fake_sequence.species)


def test_empty_flags():
    assert len(Flags.empty()) == 0 and Flags.empty().reasons == ()


def test_propagation_npz_is_laid_onto_frames_and_birds(tmp_path, fake_sequence):
    from pop3d.pipeline.outputs import write_propagation_npz
    from pop3d.pipeline.propagate import Propagation
    from pop3d.state.session_files import read_propagation_or_none as _read_propagation

    seq = fake_sequence
    frames = np.arange(5, 41)
    order = [1, 0]  # the npz lists the birds in another order
    p3 = seq.points3d[frames][:, order] + 1.0
    p2 = seq.points2d[:, frames][:, :, order] + 2.0
    box = seq.bbox[:, frames][:, :, order]
    vis = np.isfinite(p2).all(-1)
    prop = Propagation([seq.birds[i] for i in order], list(seq.point_names), frames, p3, p2, vis, box)
    ws = Workspace(root=tmp_path, trial="T")
    write_propagation_npz(ws.path("Annotation", "T.propagation.npz"), prop, [c.name for c in seq.cameras])
    problems = []
    a3, a2, abox = _read_propagation(ws, seq, problems)
    assert problems == []
    assert np.isnan(a3[:5]).all() and np.isnan(a3[41:]).all()
    assert np.allclose(a3[5:41], seq.points3d[5:41] + 1.0, equal_nan=True)
    assert np.allclose(a2[:, 5:41], seq.points2d[:, 5:41] + 2.0, equal_nan=True)
    assert np.allclose(abox[:, 5:41], seq.bbox[:, 5:41], equal_nan=True)
    s = Session(seq, a3, a2, abox)
    assert s.points2d is not seq.points2d and np.allclose(s.points3d[10], a3[10], equal_nan=True)


def test_propagation_npz_mismatch_is_reported(tmp_path, fake_sequence):
    from pop3d.state.session_files import read_propagation_or_none as _read_propagation

    ws = Workspace(root=tmp_path, trial="T")
    ws.path("Annotation", "T.propagation.npz").write_bytes(b"not an npz")
    problems = []
    assert _read_propagation(ws, fake_sequence, problems) == (None, None, None)
    assert "unreadable" in problems[0]
