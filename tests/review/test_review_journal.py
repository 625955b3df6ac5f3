"""The edit document: write-ahead journal, recovery after kill -9, undo across reopen (GUI-free)."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path


from pop3d.annotation.store import NOT_VISIBLE, SetPoint, SetPoints
from pop3d.review.document import EditDocument
from pop3d.review.fixes import SetFix
from pop3d.review.verdicts import SetVerdict
from pop3d.species import default_species
from pop3d.state.history import History

CAMS = ["Cam1", "Cam2", "Cam3", "Cam4"]
BIRDS = ["452_0107", "453_0107"]
REPO = Path(__file__).resolve().parents[2]


def _open(root):
    return EditDocument.open(root, "T", CAMS, BIRDS, default_species())


def test_every_edit_is_journaled_before_it_is_applied(tmp_path):
    doc = _open(tmp_path)
    seen = []

    def check(c, f):  # runs while the command is applied: its record must already be on disk
        seen.append(json.loads(doc.journal.path.read_text().splitlines()[-1])["op"])

    doc.annotations.changed.connect(check)
    doc.edits.push(SetPoint(doc.annotations, 0, 5, 0, "hd_beak", (10.5, 20.25)))
    doc.edits.undo()
    doc.edits.redo()
    assert seen == ["push", "undo", "redo"]


def test_reopen_replays_unsaved_edits_with_undo(tmp_path):
    doc = _open(tmp_path)
    a = doc.annotations
    doc.edits.push(SetPoint(a, 0, 5, 0, "hd_beak", (10.5, 20.25)))
    doc.save()
    doc.edits.push(SetPoint(a, 1, 5, 0, "hd_beak", (30.0, 40.0)))
    doc.edits.push(SetPoint(a, 2, 5, 1, "bp_tail", NOT_VISIBLE))
    with doc.edits.group("three clicks"):
        for c in range(3):
            doc.edits.push(SetPoint(a, c, 9, 1, "hd_nose", (c + 1.0, 2.0)))
    doc.edits.push(SetVerdict(doc.verdicts, 5, BIRDS[0], "hd", "reject"))
    doc.edits.push(SetFix(doc.fixes, 5, BIRDS[0], "hd_beak", [1.0, 2.0, 3.0]))
    doc.edits.undo()  # the fix
    doc.edits.undo()  # the verdict
    doc.edits.redo()  # the verdict again
    doc.edits.undo()  # the pre-save click is undone after the save... later
    doc.close()
    state = doc.snapshot()
    doc2 = _open(tmp_path)  # no save: everything comes back from the journal
    assert doc2.snapshot() == state
    assert doc2.recovered > 0 and not doc2.history.is_clean
    # the history came back too: undo the group of three clicks, redo it
    assert doc2.edits.undo() and doc2.annotations.get(0, 9, 1, "hd_nose") is None
    assert doc2.edits.redo() and doc2.annotations.get(2, 9, 1, "hd_nose") == (3.0, 2.0)


def test_undo_of_a_step_from_before_the_snapshot_survives_reopen(tmp_path):
    doc = _open(tmp_path)
    doc.edits.push(SetPoint(doc.annotations, 0, 3, 0, "hd_beak", (1.0, 2.0)))
    doc.save()
    doc.close()
    doc2 = _open(tmp_path)
    doc2.edits.push(SetPoint(doc2.annotations, 0, 3, 0, "hd_beak", (5.0, 6.0)))
    doc2.edits.push(SetPoints(doc2.annotations, [(1, 3, 0, "hd_beak", (7.0, 8.0))]))
    doc2.edits.undo()
    doc2.edits.undo()
    doc2.close()
    doc3 = _open(tmp_path)
    assert doc3.annotations.get(0, 3, 0, "hd_beak") == (1.0, 2.0)
    assert doc3.annotations.get(1, 3, 0, "hd_beak") is None
    doc3.edits.redo()
    assert doc3.annotations.get(0, 3, 0, "hd_beak") == (5.0, 6.0)


def test_save_writes_the_files_the_pipeline_and_export_read(tmp_path):
    doc = _open(tmp_path)
    doc.edits.push(SetPoint(doc.annotations, 0, 3, 0, "hd_beak", (1.0, 2.0)))
    doc.edits.push(SetVerdict(doc.verdicts, 3, BIRDS[0], "", "accept"))
    paths = doc.save()
    assert [p.relative_to(tmp_path).as_posix() for p in paths] == [
        "Data/T.annotations.csv", "QA/verdicts.csv", "QA/fixes.csv"]
    assert doc.history.is_clean
    doc.close()
    os.unlink(doc.journal.path)  # without a journal the files are the state
    doc2 = _open(tmp_path)
    assert doc2.snapshot() == doc.snapshot()


def test_torn_last_record_is_ignored(tmp_path):
    doc = _open(tmp_path)
    doc.edits.push(SetPoint(doc.annotations, 0, 3, 0, "hd_beak", (1.0, 2.0)))
    doc.close()
    with open(doc.journal.path, "a") as fh:
        fh.write('{"op":"push","cmd":{"type":"SetPo')
    doc2 = _open(tmp_path)
    assert doc2.annotations.get(0, 3, 0, "hd_beak") == (1.0, 2.0)
    assert any("torn" in p for p in doc2.problems)
    doc2.edits.push(SetPoint(doc2.annotations, 1, 3, 0, "hd_beak", (3.0, 4.0)))
    doc2.close()
    doc3 = _open(tmp_path)  # the journal was rewritten: no corrupt line in the middle
    assert doc3.annotations.get(1, 3, 0, "hd_beak") == (3.0, 4.0) and not doc3.problems


def test_edits_pushed_on_the_history_directly_are_snapshotted(tmp_path):
    h = History()
    doc = EditDocument.open(tmp_path, "T", CAMS, BIRDS, default_species(), history=h)
    h.push(SetPoint(doc.annotations, 0, 3, 0, "hd_beak", (1.0, 2.0)))  # behind the journal's back
    doc.edits.push(SetPoint(doc.annotations, 1, 3, 0, "hd_beak", (3.0, 4.0)))
    doc.close()
    doc2 = _open(tmp_path)
    assert doc2.annotations.get(0, 3, 0, "hd_beak") == (1.0, 2.0)
    assert doc2.annotations.get(1, 3, 0, "hd_beak") == (3.0, 4.0)


_CHILD = textwrap.dedent("""
    import os, signal, sys
    sys.path.insert(0, %(repo)r)
    from pop3d.annotation.store import SetPoint
    from pop3d.review.document import EditDocument
    from pop3d.review.verdicts import SetVerdict
    from pop3d.species import default_species
    doc = EditDocument.open(%(root)r, "T", %(cams)r, %(birds)r, default_species())
    for i in range(20):
        doc.edits.push(SetPoint(doc.annotations, i %% 4, i, 0, "hd_beak", (i + 0.25, 2.0 * i)))
    doc.edits.push(SetVerdict(doc.verdicts, 3, %(birds)r[1], "bp", "reject", "swap"))
    doc.edits.undo()
    doc.edits.redo()
    os.kill(os.getpid(), signal.SIGKILL)
""")


def test_kill_9_loses_nothing_that_was_journaled(tmp_path):
    code = _CHILD % {"repo": str(REPO), "root": str(tmp_path), "cams": CAMS, "birds": BIRDS}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGKILL, r.stderr
    doc = _open(tmp_path)
    for i in range(20):
        assert doc.annotations.get(i % 4, i, 0, "hd_beak") == (i + 0.25, 2.0 * i)
    assert doc.verdicts.get(3, BIRDS[1], "bp") == ("reject", "swap")
    assert len(doc.annotations) == 20 and len(doc.verdicts) == 1
    assert doc.recovered == 23  # 21 pushes, an undo and a redo


def test_a_corrupt_or_non_utf8_record_is_skipped_and_the_later_ones_kept(tmp_path):
    doc = _open(tmp_path)
    for i in range(3):
        doc.edits.push(SetPoint(doc.annotations, 0, i, 0, "hd_beak", (i + 1.0, 2.0)))
    doc.close()
    lines = doc.journal.path.read_bytes().split(b"\n")
    lines[2] = b'{"op":"push","cmd":{"type":"SetPoint","c":0,"f":1\xff\xfe'  # the second click: damaged bytes
    lines.insert(3, b"this is not json")
    doc.journal.path.write_bytes(b"\n".join(lines))
    damaged = doc.journal.path.read_bytes()
    doc2 = _open(tmp_path)
    assert doc2.annotations.get(0, 0, 0, "hd_beak") == (1.0, 2.0)
    assert doc2.annotations.get(0, 1, 0, "hd_beak") is None  # the damaged record only
    assert doc2.annotations.get(0, 2, 0, "hd_beak") == (3.0, 2.0)  # a later record is kept
    assert any("not UTF-8" in p for p in doc2.problems) and any("corrupt record" in p for p in doc2.problems)
    copies = list((tmp_path / "autosave").glob("T.journal.damaged-*.jsonl"))
    assert len(copies) == 1 and copies[0].read_bytes() == damaged
    assert any(str(copies[0]) in p for p in doc2.problems)
    doc2.close()
    doc3 = _open(tmp_path)  # rewritten from the recovered state: nothing later was dropped
    assert doc3.annotations.get(0, 2, 0, "hd_beak") == (3.0, 2.0) and not doc3.problems


def test_the_journal_observes_the_one_history_drags_and_seals_included(tmp_path):
    doc = _open(tmp_path)
    assert doc.edits is doc.history  # one push API
    a, h = doc.annotations, doc.history
    for x in (1.0, 2.0, 3.0):  # one drag: merges into one undo step
        h.push(SetPoint(a, 0, 4, 0, "hd_beak", (x, 0.0), drag=1))
    h.seal()  # the gesture ends: the next drag of the same point is a new step
    for x in (4.0, 5.0):
        h.push(SetPoint(a, 0, 4, 0, "hd_beak", (x, 0.0), drag=1))
    assert len(h) == 2
    doc.close()
    doc2 = _open(tmp_path)
    assert len(doc2.history) == 2 and doc2.annotations.get(0, 4, 0, "hd_beak") == (5.0, 0.0)
    doc2.history.undo()
    assert doc2.annotations.get(0, 4, 0, "hd_beak") == (3.0, 0.0)
    doc2.history.undo()
    assert doc2.annotations.get(0, 4, 0, "hd_beak") is None
