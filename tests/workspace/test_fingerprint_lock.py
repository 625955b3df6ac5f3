"""File fingerprints and the workspace lock."""

import multiprocessing as mp
import os
import time

import pytest

from pop3d.fingerprint import Fingerprint, changed, fingerprint
from pop3d.lock import LockTimeout, workspace_lock


def test_fingerprint_sees_content_not_mtime(tmp_path):
    f = tmp_path / "a.csv"
    f.write_text("1,2\n")
    fp = fingerprint(f)
    assert fp.exists and fp.size == 4 and len(fp.sha256) == 64
    os.utime(f, (1, 1))                                  # touched, same content
    assert changed([fp]) == []
    f.write_text("1,3\n")                                # same size, new content
    assert changed([fp.to_dict()]) == [f]
    assert Fingerprint.from_dict(fp.to_dict()) == fp


def test_missing_and_appearing_files(tmp_path):
    f = tmp_path / "later.csv"
    fp = fingerprint(f)
    assert not fp.exists and changed([fp]) == []
    f.write_text("x")
    assert changed([fp]) == [f]


def _hold(root, seconds, started):
    with workspace_lock(root):
        started.set()
        time.sleep(seconds)


def test_lock_excludes_another_process_and_is_released_when_it_dies(tmp_path):
    ctx = mp.get_context("spawn")
    started = ctx.Event()
    p = ctx.Process(target=_hold, args=(tmp_path, 30, started))
    p.start()
    try:
        assert started.wait(30)
        with pytest.raises(LockTimeout, match=str(tmp_path)):
            with workspace_lock(tmp_path, timeout_s=0.2):
                pass
        p.kill()                                         # kill -9: the kernel releases the lock
        p.join(10)
        with workspace_lock(tmp_path, timeout_s=5):
            pass
    finally:
        if p.is_alive():
            p.kill()
