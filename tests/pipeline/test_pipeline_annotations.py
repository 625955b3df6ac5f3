"""Annotation store, undoable commands, History, and both file formats."""

import pytest

from pop3d.errors import FormatError, Pop3dError
from pop3d.annotation.store import (
    NOT_VISIBLE, AnnotationStore, ClearPoints, SetPoint, SetPoints, read_annotations, read_reference_csv,
    write_annotations, write_reference_csv)
from pop3d.state.history import History

KP = ["hd_beak", "hd_nose", "bp_tail"]


@pytest.fixture
def store():
    return AnnotationStore(["Cam1", "Cam2"], ["1_0107", "22_0107"], KP)


def test_set_undo_redo_and_signals(store):
    h = History()
    seen, hist = [], []
    store.changed.connect(lambda c, f: seen.append((c, f)))
    h.changed.connect(lambda: hist.append(1))
    h.push(SetPoint(store, "Cam2", 40, "22_0107", "hd_nose", (10.5, 20.25)))
    assert store.get("Cam2", 40, "22_0107", "hd_nose") == (10.5, 20.25)
    assert seen == [(1, 40)] and hist and h.can_undo and "hd_nose" in h.undo_text
    h.push(SetPoint(store, "Cam2", 40, "22_0107", "hd_nose", NOT_VISIBLE))
    assert store.get(1, 40, 1, 1) == NOT_VISIBLE
    h.undo()
    assert store.get(1, 40, 1, 1) == (10.5, 20.25)
    h.undo()
    assert store.get(1, 40, 1, 1) is None and not h.can_undo and h.can_redo
    h.redo()
    h.redo()
    assert store.get(1, 40, 1, 1) == NOT_VISIBLE and not h.can_redo


def test_drag_merges_into_one_step(store):
    h = History()
    h.push(SetPoint(store, 0, 5, 0, 0, (1, 1)))
    for x in range(2, 12):
        h.push(SetPoint(store, 0, 5, 0, 0, (x, x), drag=7))
    assert len(h) == 2 and store.get(0, 5, 0, 0) == (11.0, 11.0)
    h.undo()
    assert store.get(0, 5, 0, 0) == (1.0, 1.0)
    h.push(SetPoint(store, 0, 5, 0, 0, (3, 3), drag=8))
    h.seal()
    h.push(SetPoint(store, 0, 5, 0, 0, (4, 4), drag=8))
    assert len(h) == 3  # sealed: the second press starts a new step


def test_group_and_rollback(store):
    h = History()
    with h.group("two clicks"):
        h.push(SetPoint(store, 0, 1, 0, 0, (1, 2)))
        h.push(SetPoint(store, 1, 1, 0, 0, (3, 4)))
    assert len(h) == 1 and h.undo_text == "two clicks"
    with pytest.raises(Pop3dError):
        with h.group("bad"):
            h.push(SetPoint(store, 0, 2, 0, 0, (5, 6)))
            h.push(SetPoint(store, 0, 2, "nobody", 0, (5, 6)))
    assert store.get(0, 2, 0, 0) is None and len(h) == 1  # rolled back
    h.undo()
    assert store.get(0, 1, 0, 0) is None and store.get(1, 1, 0, 0) is None


def test_clean_mark(store):
    h = History()
    h.push(SetPoint(store, 0, 1, 0, 0, (1, 2)))
    h.set_clean()
    assert h.is_clean
    h.push(SetPoint(store, 0, 1, 0, 0, (2, 2), drag=1))
    h.push(SetPoint(store, 0, 1, 0, 0, (3, 2), drag=1))
    assert not h.is_clean and len(h) == 2
    h.undo()
    assert h.is_clean


def test_clear_points(store):
    h = History()
    h.push(SetPoints(store, [("Cam1", 3, b, k, (1.0 + i, 2.0)) for i, (b, k) in
                             enumerate([(b, k) for b in store.birds for k in KP])]))
    h.push(ClearPoints(store, "Cam1", 3, "1_0107"))
    assert all(store.get(0, 3, 0, k) is None for k in KP) and store.get(0, 3, 1, 0) is not None
    h.undo()
    assert store.get(0, 3, 0, 2) == (3.0, 2.0)


def test_unknown_names_are_named(store):
    with pytest.raises(Pop3dError, match="unknown bird '9_0107'"):
        SetPoint(store, "Cam1", 0, "9_0107", "hd_beak", (1, 2))
    with pytest.raises(Pop3dError, match="unknown keypoint 'hd_ear'"):
        SetPoint(store, "Cam1", 0, "1_0107", "hd_ear", (1, 2))
    with pytest.raises(Pop3dError, match="unknown camera"):
        SetPoint(store, "Cam9", 0, "1_0107", "hd_beak", (1, 2))


def test_native_round_trip(store, tmp_path):
    h = History()
    h.push(SetPoint(store, "Cam1", 10, "1_0107", "hd_beak", (100.125, 200.5)))
    h.push(SetPoint(store, "Cam2", 10, "22_0107", "bp_tail", NOT_VISIBLE))
    h.push(SetPoint(store, "Cam2", 12, "1_0107", "hd_nose", (3.0, 4.0)))
    p = write_annotations(tmp_path / "a.csv", store)
    other = AnnotationStore(store.cameras, store.birds, KP)
    History().push(read_annotations(p, other))
    assert other.get("Cam1", 10, "1_0107", "hd_beak") == (100.125, 200.5)
    assert other.get("Cam2", 10, "22_0107", "bp_tail") == NOT_VISIBLE
    assert len(other) == 3 and other.frames() == [10, 12]


def test_native_bad_rows(store, tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("camera,frame,bird,keypoint,x,y,state\nCam1,3,1_0107,hd_ear,1,2,clicked\n")
    with pytest.raises(FormatError, match=r"line 2.*hd_ear"):
        read_annotations(p, store)


def test_reference_round_trip(store, tmp_path):
    h = History()
    h.push(SetPoint(store, "Cam1", 7, "1_0107", "hd_beak", (100, 200)))
    h.push(SetPoint(store, "Cam1", 9, "22_0107", "bp_tail", (5, 6)))
    p = write_reference_csv(tmp_path / "Cam1_T.csv", store, "Cam1")
    head = p.read_text().splitlines()[0]
    assert head.startswith("frame,1_0107_hd_beak_x,1_0107_hd_beak_y,1_0107_hd_nose_x")
    other = AnnotationStore(store.cameras, store.birds, KP)
    History().push(read_reference_csv(p, other, "Cam1"))
    assert other.get("Cam1", 7, "1_0107", "hd_beak") == (100.0, 200.0)
    assert other.get("Cam1", 7, "1_0107", "hd_nose") is None  # 0 = not annotated
    assert len(other) == 2


def test_reference_unknown_bird_column(store, tmp_path):
    p = tmp_path / "Cam1_T.csv"
    p.write_text("frame,5_0107_hd_beak_x,5_0107_hd_beak_y\n1,3,4\n")
    with pytest.raises(FormatError, match="5_0107_hd_beak_x"):
        read_reference_csv(p, store, "Cam1")


def test_history_limit_and_clear(store):
    h = History(limit=3)
    for i in range(5):
        h.push(SetPoint(store, 0, i, 0, 0, (i, i)))
    assert len(h) == 3
    while h.undo():
        pass
    assert store.get(0, 1, 0, 0) == (1.0, 1.0) and store.get(0, 2, 0, 0) is None
    h.clear()
    assert not h.can_undo and not h.can_redo and h.is_clean


def test_choose_frames_spreads_and_checks():
    import numpy as np

    from pop3d.pipeline.simulate import choose_frames

    f = choose_frames(0, 299, 5, np.random.default_rng(0))
    assert len(set(f)) == 5 and all(60 * i <= x < 60 * (i + 1) for i, x in enumerate(f))
    with pytest.raises(Pop3dError, match="--frames"):
        choose_frames(0, 3, 10, np.random.default_rng(0))


def test_choose_frames_is_the_same_for_sync_spans_that_end_differently():
    """An assembled sequence's sync maps frames 2-299 of a 301-frame video whose original maps 0-300: with one
    seed both draw the same frames (moved inside where a draw falls outside), so their clicks compare."""
    import numpy as np

    from pop3d.pipeline.simulate import choose_frames

    for seed in range(50):
        a = choose_frames(0, 300, 20, np.random.default_rng(seed), within=(0, 300))
        b = choose_frames(0, 300, 20, np.random.default_rng(seed), within=(2, 299))
        assert ((b >= 2) & (b <= 299)).all() and len(set(b)) == 20
        assert (a == np.clip(b, 0, 300)).sum() >= 18 and (a[1:-1] == b[1:-1]).all()
    # stretches shorter than what lies outside: two draws would land on one frame, so drawn inside instead
    c = choose_frames(0, 29, 10, np.random.default_rng(0), within=(8, 21))
    assert len(set(c)) == 10 and ((c >= 8) & (c <= 21)).all()
