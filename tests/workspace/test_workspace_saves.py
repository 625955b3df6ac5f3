"""The workspace owns its files: stale autosaves never win, saves are compare-and-swap, several processes."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pop3d.errors import ConflictError
from pop3d.annotation.store import AnnotationStore, SetPoint
from pop3d.review.document import EditDocument
from pop3d.review.verdicts import SetVerdict, VerdictStore, read_verdicts
from pop3d.species import default_species
from pop3d.workspace import Workspace

CAMS = ["Cam1", "Cam2", "Cam3", "Cam4"]
BIRDS = ["452_0107", "453_0107"]
REPO = Path(__file__).resolve().parents[2]


def _open(root, **kw):
    return EditDocument.open(root, "T", CAMS, BIRDS, default_species(), **kw)


def _add_verdict_on_disk(root, line):
    """Another process appends a verdict row (as a user with a text editor, or a script, would)."""
    p = Path(root) / "QA" / "verdicts.csv"
    text = p.read_text() if p.exists() else "frame,bird,body_part,verdict,note\n"
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text + line + "\n")


def _other_writes_clicks(root, entries):
    """Another process (a script, the CLI) writes clicks to Data/T.annotations.csv through the workspace."""
    store = AnnotationStore(CAMS, BIRDS, list(default_species().keypoint_names))
    for c, f, b, k, xy in entries:
        SetPoint(store, c, f, b, k, xy).redo()
    Workspace(root=root, trial="T").write_annotations(store)


def test_a_stale_journal_is_set_aside_and_the_newer_files_are_shown(tmp_path):
    doc = _open(tmp_path)
    doc.history.push(SetPoint(doc.annotations, 0, 5, 0, "hd_beak", (10.0, 20.0)))  # unsaved, journaled
    doc.close()
    _other_writes_clicks(tmp_path, [(1, 7, 1, "bp_tail", (30.0, 40.0))])
    _add_verdict_on_disk(tmp_path, '7,453_0107,bp,reject,"swap, seen\nin Cam2"')
    doc2 = _open(tmp_path)  # non-interactive: never restores over newer files
    assert doc2.annotations.get(1, 7, 1, "bp_tail") == (30.0, 40.0)
    assert doc2.annotations.get(0, 5, 0, "hd_beak") is None
    assert doc2.verdicts.get(7, BIRDS[1], "bp") == ("reject", "swap, seen\nin Cam2")
    assert "set aside" in doc2.notice and "\n" not in doc2.notice and doc2.stale
    aside = list((tmp_path / "autosave").glob("T.journal.set-aside-*.jsonl"))
    pushed = [json.loads(line)["cmd"] for line in aside[0].read_text().splitlines()
              if json.loads(line).get("op") == "push"]
    assert len(aside) == 1 and [(c["c"], c["f"], c["new"]) for c in pushed] == [(0, 5, [10.0, 20.0])]
    doc2.history.push(SetVerdict(doc2.verdicts, 9, BIRDS[0], "", "accept"))
    doc2.save()
    rows = read_verdicts(doc2.verdicts_path, VerdictStore(BIRDS))
    assert [r[0] for r in rows] == [7, 9]


def test_clicks_from_annotate_sim_after_an_autosave_are_what_reopening_shows(tmp_path):
    from pop3d.cli import main as cli
    from pop3d.synth import synthesize

    seq = synthesize(tmp_path / "data", birds=2, seconds=2, seed=5, resolution=(960, 540), video=False,
                     progress=False)
    ws = tmp_path / "ws"
    from pop3d.io.dataset import read_sequence

    s = read_sequence(seq)
    args = (ws, s.name, s.camera_names, s.birds, s.species)
    doc = EditDocument.open(*args)
    doc.history.push(SetPoint(doc.annotations, 0, 1, 0, 0, (1.0, 2.0)))
    doc.close()
    assert cli(["annotate-sim", str(seq), "--workspace", str(ws), "--frames", "3", "--seed", "2"]) == 0
    _add_verdict_on_disk(ws, f"3,{s.birds[0]},hd,reject,from the CLI")
    disk = AnnotationStore(s.camera_names, s.birds, list(s.species.keypoint_names))
    Workspace(seq, ws).read_annotations(disk)
    doc2 = EditDocument.open(*args)
    frames, xy, st = doc2.annotations.arrays()
    f2, xy2, st2 = disk.arrays()
    assert frames.tolist() == f2.tolist() and (st == st2).all() and len(doc2.annotations) == len(disk) > 0
    assert doc2.verdicts.get(3, s.birds[0], "hd") == ("reject", "from the CLI")
    assert "set aside" in doc2.notice


def test_a_journal_without_fingerprints_counts_as_stale(tmp_path):
    doc = _open(tmp_path)
    doc.history.push(SetPoint(doc.annotations, 0, 5, 0, "hd_beak", (10.0, 20.0)))
    state = doc.snapshot()
    doc.close()
    doc.journal.path.write_text(json.dumps({"op": "snapshot", "state": state}) + "\n")  # first-landing format
    doc2 = _open(tmp_path)
    assert doc2.annotations.get(0, 5, 0, "hd_beak") is None and "set aside" in doc2.notice


def test_unchanged_files_restore_the_journal_quietly(tmp_path):
    doc = _open(tmp_path)
    doc.history.push(SetVerdict(doc.verdicts, 3, BIRDS[0], "hd", "reject"))  # the app saves verdicts at once:
    doc.save(("verdicts",))
    doc.history.push(SetPoint(doc.annotations, 0, 5, 0, "hd_beak", (10.0, 20.0)))
    doc.close()
    doc2 = _open(tmp_path)
    assert doc2.annotations.get(0, 5, 0, "hd_beak") == (10.0, 20.0) and doc2.notice == ""
    assert doc2.verdicts.get(3, BIRDS[0], "hd") == ("reject", "") and doc2.recovered == 2
    assert doc2.history.undo() and doc2.annotations.get(0, 5, 0, "hd_beak") is None


@pytest.mark.parametrize("choice", ["restore", "merge", "aside"])
def test_an_interactive_open_asks_what_to_do_with_a_stale_journal(tmp_path, choice):
    doc = _open(tmp_path)
    doc.history.push(SetPoint(doc.annotations, 0, 5, 0, "hd_beak", (10.0, 20.0)))
    doc.close()
    _add_verdict_on_disk(tmp_path, "7,453_0107,bp,reject,")
    asked = []
    doc2 = _open(tmp_path, on_stale=lambda d, changed: asked.append(changed) or choice)
    assert asked == [["verdicts"]]
    click, verdict = doc2.annotations.get(0, 5, 0, "hd_beak"), doc2.verdicts.get(7, BIRDS[1], "bp")
    assert (click, verdict) == {"restore": ((10.0, 20.0), None), "merge": ((10.0, 20.0), ("reject", "")),
                                "aside": (None, ("reject", ""))}[choice]


def test_a_save_merges_rows_changed_on_disk_and_refuses_rows_changed_on_both_sides(tmp_path):
    doc = _open(tmp_path)
    doc.history.push(SetVerdict(doc.verdicts, 1, BIRDS[0], "hd", "accept"))
    doc.save()
    doc.history.push(SetVerdict(doc.verdicts, 2, BIRDS[0], "hd", "reject"))
    _add_verdict_on_disk(tmp_path, "5,452_0107,bp,reject,added by the CLI")
    doc.save()
    assert doc.verdicts.get(5, BIRDS[0], "bp") == ("reject", "added by the CLI")  # shown at once
    assert [r[0] for r in read_verdicts(doc.verdicts_path, VerdictStore(BIRDS))] == [1, 2, 5]
    doc.history.push(SetVerdict(doc.verdicts, 1, BIRDS[0], "hd", "reject", "mine"))
    text = doc.verdicts_path.read_text().replace("1,452_0107,hd,accept,", "1,452_0107,hd,fix,theirs")
    doc.verdicts_path.write_text(text)
    before = doc.verdicts_path.read_bytes()
    with pytest.raises(ConflictError) as err:
        doc.save()
    assert err.value.conflicts == [("verdicts.csv", 1, BIRDS[0], "hd")] and "verdicts.csv 1 452_0107 hd" in str(err.value)
    assert doc.verdicts_path.read_bytes() == before  # nothing written


_SAVER = textwrap.dedent("""
    import sys
    sys.path.insert(0, %(repo)r)
    from pop3d.review.document import EditDocument
    from pop3d.review.verdicts import SetVerdict
    from pop3d.species import default_species
    doc = EditDocument.open(%(root)r, "T", %(cams)r, %(birds)r, default_species())
    print("ready", flush=True)
    sys.stdin.readline()
    for i in range(%(n)d):
        doc.history.push(SetVerdict(doc.verdicts, %(start)d + i, %(birds)r[0], "", "reject", "p%(start)d"))
        doc.save(("verdicts",))
""")


def test_two_processes_saving_verdicts_at_once_lose_nothing(tmp_path):
    procs = []
    for start in (0, 100):
        code = _SAVER % {"repo": str(REPO), "root": str(tmp_path), "cams": CAMS, "birds": BIRDS, "n": 25,
                         "start": start}
        procs.append(subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True))
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    for p in procs:  # both start saving at the same moment
        p.stdin.write("go\n")
        p.stdin.flush()
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
    frames = [r[0] for r in read_verdicts(tmp_path / "QA" / "verdicts.csv", VerdictStore(BIRDS))]
    assert frames == list(range(25)) + list(range(100, 125))


_KILLED = textwrap.dedent("""
    import sys
    sys.path.insert(0, %(repo)r)
    from pop3d.review.document import EditDocument
    from pop3d.review.verdicts import SetVerdict
    from pop3d.species import default_species
    doc = EditDocument.open(%(root)r, "T", %(cams)r, %(birds)r, default_species())
    with doc.history.group("many"):
        for i in range(3000):
            doc.history.push(SetVerdict(doc.verdicts, i, %(birds)r[i %% 2], "", "accept", "note " * 20))
    print("saving", flush=True)
    while True:
        doc.save()
""")


def test_kill_9_during_a_save_leaves_a_valid_file(tmp_path):
    for attempt in range(3):
        root = tmp_path / str(attempt)
        code = _KILLED % {"repo": str(REPO), "root": str(root), "cams": CAMS, "birds": BIRDS}
        p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        assert p.stdout.readline().strip() == "saving", p.stderr.read()[-2000:]
        time.sleep(0.2 + 0.35 * attempt)
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=60)
        path = root / "QA" / "verdicts.csv"
        if path.exists():  # killed after the first commit: the whole file, never a part of it
            assert len(read_verdicts(path, VerdictStore(BIRDS))) == 3000
        doc = _open(root)  # reopens cleanly: the edits are in the files or the journal
        assert len(doc.verdicts) == 3000


def test_an_open_document_takes_in_rows_another_process_saved(tmp_path):
    doc = _open(tmp_path)
    doc.history.push(SetPoint(doc.annotations, 0, 5, 0, "hd_beak", (10.0, 20.0)))  # unsaved
    assert doc.reload_changed() == []
    _add_verdict_on_disk(tmp_path, "8,452_0107,hd,reject,by the CLI")
    seen = []
    doc.verdicts.changed.connect(lambda f, b: seen.append((f, b)))
    assert doc.reload_changed() == ["verdicts"] and seen == [(8, BIRDS[0])]
    assert doc.verdicts.get(8, BIRDS[0], "hd") == ("reject", "by the CLI")
    assert doc.annotations.get(0, 5, 0, "hd_beak") == (10.0, 20.0) and doc.reload_changed() == []
    doc.close()
    doc2 = _open(tmp_path)  # the journal was based on the file as taken in: restored, not stale
    assert doc2.notice == "" and doc2.annotations.get(0, 5, 0, "hd_beak") == (10.0, 20.0)
    assert doc2.verdicts.get(8, BIRDS[0], "hd") == ("reject", "by the CLI")
