"""A short lock around each commit into a workspace, shared by the app, the CLI and a batch.

POSIX advisory locks (``fcntl.flock``) on ``<root>/.pop3d.lock``: released by the
kernel when the holder dies (kill -9 leaves no stale lock). Hold it only around a
commit (read-compare-write), never for a whole session.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from pathlib import Path

from .errors import Pop3dError

__all__ = ["workspace_lock", "LOCK_NAME", "LockTimeout"]

LOCK_NAME = ".pop3d.lock"


class LockTimeout(Pop3dError):
    """Another process held the workspace lock for longer than the timeout."""

    exit_code = 3


@contextlib.contextmanager
def workspace_lock(root: str | Path, timeout_s: float = 30.0, poll_s: float = 0.02):
    """Hold the exclusive lock of the folder ``root`` (created if needed).

    Parameters
    ----------
    root : str or Path
        The workspace (or export) folder.
    timeout_s : float
        Give up after this many seconds with :class:`LockTimeout` naming the folder.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    fd = os.open(root / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise LockTimeout(f"{root}: another pop3d process (the app, a command or a batch) "
                                      f"has held the workspace lock for {timeout_s:g} s; try again") from None
                time.sleep(poll_s)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
