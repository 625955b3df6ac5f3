"""Verdicts and fixes: stores, undoable commands, files (GUI-free)."""

import numpy as np
import pytest

from pop3d.errors import FormatError, Pop3dError
from pop3d.export.demo import demo_rig
from pop3d.export.loading import read_verdicts as export_read_verdicts
from pop3d.review.fixes import FixStore, SetFix, apply_fixes, load_fixes, write_fixes
from pop3d.review.verdicts import SetVerdict, VerdictStore, load_verdicts, read_verdicts, write_verdicts
from pop3d.species import default_species
from pop3d.state.history import History

BIRDS = ["452_0107", "453_0107"]


def _store():
    sp = default_species()
    return VerdictStore(BIRDS, [b.prefix for b in sp.bodies] + list(sp.keypoint_names))


def test_verdict_undo_redo_and_file_roundtrip(tmp_path):
    st, h = _store(), History()
    h.push(SetVerdict(st, 12, BIRDS[1], "hd", "reject", note="beak off"))
    h.push(SetVerdict(st, 3, BIRDS[0], "", "accept"))
    h.push(SetVerdict(st, 12, BIRDS[1], "hd", "fix"))
    assert st.get(12, BIRDS[1], "hd") == ("fix", "")
    h.undo()
    assert st.get(12, BIRDS[1], "hd") == ("reject", "beak off")
    h.undo()
    assert st.get(3, BIRDS[0]) is None
    h.redo()
    p = write_verdicts(tmp_path / "QA" / "verdicts.csv", st)
    assert p.read_text().splitlines() == ["frame,bird,body_part,verdict,note", "3,452_0107,,accept,",
                                          "12,453_0107,hd,reject,beak off"]
    st2 = _store()
    load_verdicts(p, st2)
    assert st2.rows() == st.rows()
    assert st.frame_mask(20)[[3, 12], [0, 1]].all() and st.frame_mask(20).sum() == 2


def test_export_honours_rejected_verdicts(tmp_path):
    sp = default_species()
    st = _store()
    SetVerdict(st, 4, BIRDS[0], "hd", "reject").redo()
    SetVerdict(st, 5, BIRDS[0], "", "accept").redo()
    p = write_verdicts(tmp_path / "verdicts.csv", st)
    rej = export_read_verdicts(p, BIRDS, sp, 10)
    head = np.asarray(sp.keypoint_body) == 1
    assert rej[4, 0, head].all() and not rej[4, 0, ~head].any()
    assert rej.sum() == head.sum()


@pytest.mark.parametrize("note", ["two\r\nlines", "cr\ronly", "lf\nonly", "form\x0cfeed", "line\u2028sep",
                                  'say "hi", then \'bye\'', "  spaces kept  ", "", "para\u2029graph\x1c"])
def test_verdict_notes_with_any_characters_round_trip(tmp_path, note):
    st = _store()
    SetVerdict(st, 4, BIRDS[0], "hd", "reject", note=note).redo()
    SetVerdict(st, 5, BIRDS[1], "", "accept", note="after").redo()
    p = write_verdicts(tmp_path / "QA" / "verdicts.csv", st)
    st2 = _store()
    load_verdicts(p, st2)
    assert st2.rows() == st.rows() and st2.get(4, BIRDS[0], "hd") == ("reject", note)


def test_verdict_frames_outside_the_sequence_are_refused_with_the_line(tmp_path):
    p = tmp_path / "verdicts.csv"
    p.write_text('frame,bird,body_part,verdict,note\n1,452_0107,hd,reject,"a\nb"\n12,452_0107,hd,reject,\n')
    with pytest.raises(FormatError, match=r"line 4, column 'frame'.*outside 0\.\.9"):
        read_verdicts(p, _store(), n_frames=10)
    with pytest.raises(FormatError, match=r"line 4, column 'frame'"):
        export_read_verdicts(p, BIRDS, default_species(), 10)  # export: the same reader, the same rule
    p.write_bytes(b"frame,bird,body_part,verdict\n1,452_0107,hd,reject\xff\n")
    with pytest.raises(FormatError, match="not UTF-8"):
        read_verdicts(p, _store())


@pytest.mark.parametrize("text, column", [
    ("frame,bird,body_part,verdict\nx,452_0107,hd,reject\n", "frame"),
    ("frame,bird,body_part,verdict\n1,999_0107,hd,reject\n", "bird"),
    ("frame,bird,body_part,verdict\n1,452_0107,wing,reject\n", "body_part"),
    ("frame,bird,body_part,verdict\n1,452_0107,hd,maybe\n", "verdict"),
])
def test_bad_verdict_files_name_line_and_column(tmp_path, text, column):
    p = tmp_path / "verdicts.csv"
    p.write_text(text)
    with pytest.raises(FormatError, match=f"line 2, column '{column}'"):
        read_verdicts(p, _store())


def test_missing_column_and_bad_values():
    st = _store()
    with pytest.raises(Pop3dError, match="verdict must be one of"):
        SetVerdict(st, 1, BIRDS[0], "hd", "perhaps")
    with pytest.raises(Pop3dError, match="unknown bird"):
        SetVerdict(st, 1, "nobody", "hd", "accept")


def test_fixes_survive_repropagation_and_reproject():
    sp = default_species()
    cams = demo_rig()
    F, B, P = 6, 2, sp.n_points
    rng = np.random.default_rng(0)
    p3 = rng.normal(0, 200, (F, B, P, 3)) + [0, 0, 300]
    p2 = np.stack([c.project(p3) for c in cams])
    fs, h = FixStore(BIRDS, sp.keypoint_names), History()
    X = np.array([10.0, -20.0, 250.0])
    h.push(SetFix(fs, 2, BIRDS[1], "hd_beak", X))
    k = list(sp.keypoint_names).index("hd_beak")
    pi = sp.keypoint_point_index[k]
    for run in range(2):  # a second "propagation" gives new arrays: the fix is laid on again
        new3, new2 = apply_fixes(p3 + run, p2 + run, cams, sp.keypoint_point_index, fs)
        assert np.allclose(new3[2, 1, pi], X)
        for c, cam in enumerate(cams):
            assert np.allclose(new2[c, 2, 1, pi], cam.project(X[None])[0], atol=1e-9)
        other = np.ones((F, B, P), bool)
        other[2, 1, pi] = False
        assert np.array_equal(new3[other], (p3 + run)[other])
    h.undo()
    new3, _ = apply_fixes(p3, p2, cams, sp.keypoint_point_index, fs)
    assert np.array_equal(new3, p3)


def test_fixes_file_roundtrip_and_errors(tmp_path):
    sp = default_species()
    fs = FixStore(BIRDS, sp.keypoint_names)
    SetFix(fs, 7, BIRDS[0], "bp_tail", [1.5, 2.25, 3.125]).redo()
    p = write_fixes(tmp_path / "fixes.csv", fs)
    fs2 = FixStore(BIRDS, sp.keypoint_names)
    load_fixes(p, fs2)
    assert np.array_equal(fs2.get(7, BIRDS[0], "bp_tail"), [1.5, 2.25, 3.125])
    p.write_text("frame,bird,keypoint,x,y,z\n1,452_0107,hd_wing,1,2,3\n")
    with pytest.raises(FormatError, match="line 2.*unknown keypoint"):
        load_fixes(p, fs2)
    with pytest.raises(Pop3dError, match="not finite"):
        SetFix(fs, 1, BIRDS[0], "bp_tail", [np.nan, 0, 0])
