"""Commit-a-set, roll-forward recovery and injected machine faults (pop3d.atomic)."""

import errno
import json
import os
from pathlib import Path

import pytest

from pop3d.atomic import INTENT_NAME, atomic_write, commit_set, inject_fault, recover, write_text
from pop3d.errors import EnvironmentProblem


def _tmp_files(root):
    return sorted(p.name for p in root.rglob("*.tmp"))


def test_set_commits_all_files_together(tmp_path):
    write_text(tmp_path / "a.csv", "old a\n")
    with commit_set(tmp_path) as files:
        files.write_text(tmp_path / "a.csv", "new a\n")
        files.write_text("sub/b.json", "{}")
        assert (tmp_path / "a.csv").read_text() == "old a\n"   # nothing visible before the commit
        assert not (tmp_path / "sub" / "b.json").exists()
    assert (tmp_path / "a.csv").read_text() == "new a\n"
    assert (tmp_path / "sub" / "b.json").read_text() == "{}"
    assert _tmp_files(tmp_path) == [] and not (tmp_path / INTENT_NAME).exists()


def test_error_inside_the_set_commits_nothing(tmp_path):
    write_text(tmp_path / "a.csv", "old a\n")
    with pytest.raises(RuntimeError):
        with commit_set(tmp_path) as files:
            files.write_text(tmp_path / "a.csv", "new a\n")
            raise RuntimeError("step failed")
    assert (tmp_path / "a.csv").read_text() == "old a\n"
    assert _tmp_files(tmp_path) == []


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_disk_full_or_read_only_is_an_environment_problem(tmp_path, code):
    write_text(tmp_path / "a.csv", "old a\n")
    with pytest.raises(EnvironmentProblem) as info:
        with inject_fault(code, after=1):
            with commit_set(tmp_path) as files:
                files.write_text(tmp_path / "a.csv", "new a\n")
                files.write_text(tmp_path / "b.csv", "new b\n")   # this one fails
    msg = str(info.value)
    assert str(tmp_path) in msg and "--workspace" in msg and "\n" not in msg
    assert info.value.exit_code == 3
    assert (tmp_path / "a.csv").read_text() == "old a\n" and not (tmp_path / "b.csv").exists()
    assert _tmp_files(tmp_path) == []


def test_atomic_write_fault_keeps_the_old_file(tmp_path):
    write_text(tmp_path / "a.csv", "old\n")
    with pytest.raises(EnvironmentProblem):
        with inject_fault(errno.ENOSPC):
            with atomic_write(tmp_path / "a.csv") as fh:
                fh.write("new\n")
    assert (tmp_path / "a.csv").read_text() == "old\n"


def test_recover_rolls_an_interrupted_commit_forward_and_cleans_temps(tmp_path):
    # a crash after the intent record and the first rename: b's temp is still there
    (tmp_path / "a.csv").write_text("new a\n")
    tmp_b = tmp_path / ".b.csv.x1.tmp"
    tmp_b.write_text("new b\n")
    (tmp_path / "b.csv").write_text("old b\n")
    (tmp_path / INTENT_NAME).write_text(json.dumps({"renames": [
        [str(tmp_path / ".a.csv.x0.tmp"), str(tmp_path / "a.csv")], [str(tmp_b), str(tmp_path / "b.csv")]]}))
    leftover = tmp_path / "deep" / ".c.csv.x2.tmp"
    leftover.parent.mkdir()
    leftover.write_text("half")
    done = recover(tmp_path)
    assert [p.name for p in done] == ["b.csv"]
    assert (tmp_path / "b.csv").read_text() == "new b\n"
    assert not (tmp_path / INTENT_NAME).exists() and not leftover.exists()


def test_recent_temps_of_another_writer_are_left_alone(tmp_path):
    fresh = tmp_path / ".x.csv.busy.tmp"
    fresh.write_text("being written")
    recover(tmp_path, stale_after_s=600)
    assert fresh.exists()
    os.utime(fresh, (1, 1))
    recover(tmp_path, stale_after_s=600)
    assert not fresh.exists()


def test_set_refuses_a_target_outside_its_root(tmp_path):
    from pop3d.errors import Pop3dError
    with pytest.raises(Pop3dError, match="outside"):
        with commit_set(tmp_path / "ws") as files:
            files.write_text(tmp_path / "ws" / ".." / "escape.txt", "x")
    assert not (tmp_path / "escape.txt").exists()


def test_leftovers_of_a_dead_writer_go_at_once_a_live_writers_stay(tmp_path):
    import subprocess
    import sys
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    crashed = tmp_path / f".flags.csv.{dead}-abc123.tmp"
    crashed.write_text("half")
    live = tmp_path / f".flags.csv.{os.getpid()}-def456.tmp"
    live.write_text("being written")
    with commit_set(tmp_path) as files:          # the next run cleans up what a crash left
        files.write_text("flags.csv", "frame,bird\n")
    assert not crashed.exists() and live.exists()


def test_a_failed_intent_record_leaves_no_temporary_files(tmp_path):
    with pytest.raises(EnvironmentProblem):
        with inject_fault(errno.ENOSPC, after=2):   # a.csv, b.csv staged; the intent record fails
            with commit_set(tmp_path) as files:
                files.write_text("a.csv", "a")
                files.write_text("b.csv", "b")
    assert _tmp_files(tmp_path) == [] and not (tmp_path / "a.csv").exists()


def test_a_relative_root_writes_where_its_paths_point(tmp_path, monkeypatch):
    """``commit_set("DS")`` with ``DS / "x"`` writes DS/x, not DS/DS/x (``pop3d synth DS`` did)."""
    monkeypatch.chdir(tmp_path)
    root = Path("DS")
    with commit_set(root) as files:
        files.write_text(root / "Pigeon01" / "a.txt", "a")
        files.write_bytes(root / "b.bin", b"b")
    assert (tmp_path / "DS" / "Pigeon01" / "a.txt").read_text() == "a"
    assert (tmp_path / "DS" / "b.bin").read_bytes() == b"b"
    assert not (tmp_path / "DS" / "DS").exists()


def test_a_set_renames_only_after_every_file_is_on_disk(tmp_path, monkeypatch):
    """The files of a set are fsynced on threads while the writer goes on; the renames wait."""
    import threading

    from pop3d import atomic

    synced, renamed_after, release = set(), [], threading.Event()
    real_fsync, real_replace = os.fsync, os.replace
    writer = threading.get_ident()

    def held_fsync(fd):
        if threading.get_ident() != writer:                              # a set's file, not the folder
            assert release.wait(30)
            real_fsync(fd)
            synced.add(os.fstat(fd).st_ino)
            return
        real_fsync(fd)

    def replace(src, dst):
        if str(dst).endswith(".csv"):                                    # not the intent record
            renamed_after.append(os.stat(src).st_ino in synced)
        real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "fsync", held_fsync)
    monkeypatch.setattr(atomic.os, "replace", replace)
    with commit_set(tmp_path) as files:
        for name in "abcd":
            files.write_text(tmp_path / f"{name}.csv", name * 1000)
        assert synced == set()                  # the writer went on while the four fsyncs wait ...
        release.set()
    assert renamed_after == [True] * 4          # ... and the renames waited for them
    assert [(tmp_path / f"{n}.csv").read_text() for n in "abcd"] == [n * 1000 for n in "abcd"]
    assert _tmp_files(tmp_path) == [] and not (tmp_path / INTENT_NAME).exists()


def test_a_failed_fsync_commits_nothing_and_names_the_folder(tmp_path, monkeypatch):
    import threading

    from pop3d import atomic

    write_text(tmp_path / "a.csv", "old a\n")
    real_fsync, writer = os.fsync, threading.get_ident()

    def full(fd):
        if threading.get_ident() != writer and os.fstat(fd).st_size == len("new b, longer\n"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))    # the disk filled as b was flushed
        real_fsync(fd)

    monkeypatch.setattr(atomic.os, "fsync", full)
    (tmp_path / "sub").mkdir()
    with pytest.raises(EnvironmentProblem, match="disk is full") as err:
        with commit_set(tmp_path) as files:
            files.write_text(tmp_path / "a.csv", "new a\n")
            files.write_text(tmp_path / "sub" / "b.csv", "new b, longer\n")
    assert str(tmp_path / "sub") in str(err.value)
    assert (tmp_path / "a.csv").read_text() == "old a\n" and not (tmp_path / "sub" / "b.csv").exists()
    assert _tmp_files(tmp_path) == [] and not (tmp_path / INTENT_NAME).exists()
