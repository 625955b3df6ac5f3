"""Atomic file writes: a temporary file in the same folder, fsync, then rename.

A crash or a full disk in the middle of a save leaves the previous file intact,
never a half-written one. :func:`commit_set` commits several files together: all of
them are written and fsynced first, then an intent record lists the renames, then
the renames run; a crash during the renames is rolled forward by
:func:`recover` (called by every step before it writes), so a reader never sees a
mixed set of old and new outputs after the next run starts. Leftover ``.tmp`` files
from a crash are removed by :func:`recover` too.

Errors of the machine (disk full, read-only folder, no permission) are raised as
:class:`~pop3d.errors.EnvironmentProblem` naming the folder and the fix; tests inject
them with :func:`inject_fault` (CI runs as root, where ``chmod`` cannot make a folder
read-only).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
import time
from pathlib import Path

from .errors import EnvironmentProblem
from .names import inside_root

__all__ = ["atomic_write", "write_text", "write_bytes", "commit_set", "FileSet", "recover",
           "inject_fault", "environment_problem", "INTENT_NAME"]

#: Name of the intent record of a commit in progress (in the set's root folder).
INTENT_NAME = ".pop3d-commit.json"
_TMP_SUFFIX = ".tmp"
_ENV_ERRNOS = {errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT}
_faults: list[tuple[int, int]] = []  # (errno, writes to let through first), set by inject_fault


def environment_problem(exc: OSError, folder: str | Path) -> EnvironmentProblem | OSError:
    """Turn a disk-full / read-only / permission error into a one-line :class:`EnvironmentProblem`.

    Other ``OSError`` values are returned unchanged (they are bugs or bad input).
    """
    if exc.errno not in _ENV_ERRNOS:
        return exc
    what = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is exceeded",
            errno.EROFS: "the folder is on a read-only file system"}.get(exc.errno, "no permission to write")
    return EnvironmentProblem(f"{folder}: cannot write: {what} ({os.strerror(exc.errno)}); free space, "
                              "or write elsewhere with --workspace DIR (or --out DIR)")


@contextlib.contextmanager
def inject_fault(code: int = errno.ENOSPC, after: int = 0):
    """Test hook: the write after ``after`` successful atomic writes fails with ``OSError(code)``."""
    _faults.append((code, after))
    try:
        yield
    finally:
        _faults.clear()


def _maybe_fault(path: Path) -> None:
    if not _faults:
        return
    code, after = _faults[0]
    if after > 0:
        _faults[0] = (code, after - 1)
        return
    raise OSError(code, os.strerror(code), str(path))


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", encoding: str | None = "utf-8", newline: str | None = ""):
    """Open a temporary file for writing and move it over ``path`` on success.

    Parameters
    ----------
    path : str or Path
        Destination. Its folder is created if needed.
    mode : {"w", "wb"}
        Text or binary.
    encoding, newline
        Passed to ``open`` in text mode. ``newline=""`` keeps ``\\n`` as written.

    Yields
    ------
    file object
        Write to it; on normal exit it is flushed, fsynced and renamed.
    """
    path = Path(path)
    try:
        with _staged(path, mode, encoding, newline) as (fh, tmp):
            yield fh
        os.replace(tmp, path)
    except OSError as exc:
        raise environment_problem(exc, path.parent) from exc
    _fsync_dir(path.parent)


@contextlib.contextmanager
def _staged(path: Path, mode: str, encoding, newline, sync=None):
    """A fsynced temporary file beside ``path``: yields (file, temp path); removed on error.

    ``sync``: called with a duplicate of the file's descriptor once it is written and flushed,
    to fsync (and close) it later; default: fsynced here, before the file is closed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _maybe_fault(path)
    # the writer's pid is in the name, so recover() can tell a crashed writer's leftovers
    # (its process is gone) from another live writer's temporary file
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}-", suffix=_TMP_SUFFIX, dir=path.parent)
    os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
    binary = "b" in mode
    try:
        with os.fdopen(fd, "wb" if binary else "w",
                       **({} if binary else {"encoding": encoding, "newline": newline})) as fh:
            yield fh, tmp
            fh.flush()
            if sync is None:
                os.fsync(fh.fileno())
            else:
                sync(os.dup(fh.fileno()))
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


class FileSet:
    """Files written together and committed together (see :func:`commit_set`).

    Parameters
    ----------
    root : Path
        The folder that owns the set (a workspace, an export folder); every file must
        lie inside it, and the intent record of the commit is written there.
    """
    def __init__(self, root):
        self._given = Path(root)
        self.root = self._given.absolute()
        self._staged: list[tuple[str, Path]] = []
        self._syncs: list = []  # (target, Future) of each file's fsync
        self._syncer = None

    def _sync_later(self, target: Path):
        """A ``sync`` for :func:`_staged`: the file is fsynced on one of :data:`SYNC_THREADS` threads
        while the writer goes on (a thread blocked in fsync costs no CPU); :meth:`commit`
        waits for every fsync before the renames, so each file is on disk before it is visible."""
        from concurrent.futures import ThreadPoolExecutor

        def sync(fd: int) -> None:
            if self._syncer is None:
                self._syncer = ThreadPoolExecutor(SYNC_THREADS, thread_name_prefix="pop3d-fsync")
            self._syncs.append((target, self._syncer.submit(_fsync_and_close, fd)))
        return sync

    def _wait_for_syncs(self) -> None:
        """Wait for every pending fsync; raise the first one's error (after waiting for all)."""
        failed = None
        for target, job in self._syncs:
            try:
                job.result()
            except OSError as exc:
                failed = failed or (target, exc)
        self._syncs.clear()
        if self._syncer is not None:
            self._syncer.shutdown()
            self._syncer = None
        if failed is not None:
            raise environment_problem(failed[1], failed[0].parent) from failed[1]

    def _target(self, path: str | Path) -> Path:
        """The file ``path`` names: absolute; relative to the current folder when it was built from a
        relative root (``Path("DS") / "a.csv"`` with root ``"DS"``); else relative to the root."""
        target = Path(path)
        if target.is_absolute():
            return target
        given = self._given.parts
        if not self._given.is_absolute() and target.parts[:len(given)] == given:
            return target.absolute()
        return self.root / target

    @contextlib.contextmanager
    def open(self, path: str | Path, mode: str = "w", encoding: str | None = "utf-8", newline: str | None = ""):
        """Stage ``path`` (inside :attr:`root`): yields a file; nothing is visible before commit."""
        target = self._target(path)
        inside_root(self.root, os.path.relpath(target, self.root))
        try:
            with _staged(target, mode, encoding, newline, self._sync_later(target)) as (fh, tmp):
                yield fh
        except OSError as exc:
            raise environment_problem(exc, target.parent) from exc
        self._staged.append((tmp, target))

    def write_text(self, path: str | Path, text: str) -> Path:
        """Stage ``text`` for ``path``."""
        with self.open(path, "w") as fh:
            fh.write(text)
        return Path(path)

    def write_bytes(self, path: str | Path, data: bytes) -> Path:
        """Stage ``data`` for ``path``."""
        with self.open(path, "wb") as fh:
            fh.write(data)
        return Path(path)

    @property
    def paths(self) -> list[Path]:
        """The final paths staged so far."""
        return [t for _, t in self._staged]

    def commit(self) -> None:
        """Make every staged file visible once each is fsynced: intent record, renames, then the
        record is removed."""
        try:
            self._wait_for_syncs()
        except BaseException:
            self.abort()
            raise
        if not self._staged:
            return
        intent = self.root / INTENT_NAME
        pairs = [[str(tmp), str(target)] for tmp, target in self._staged]
        try:
            write_text(intent, json.dumps({"renames": pairs}))
        except BaseException:
            self.abort()
            raise
        try:
            for tmp, target in self._staged:
                os.replace(tmp, target)
            for folder in {t.parent for _, t in self._staged}:
                _fsync_dir(folder)
            intent.unlink()
        except OSError as exc:
            raise environment_problem(exc, self.root) from exc
        self._staged.clear()

    def abort(self) -> None:
        """Remove every staged temporary file; the previous files stay as they were."""
        with contextlib.suppress(OSError):
            self._wait_for_syncs()
        for tmp, _ in self._staged:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        self._staged.clear()


@contextlib.contextmanager
def commit_set(root: str | Path):
    """Write several files and commit them together.

    Examples
    --------
    >>> with commit_set(workspace.root) as files:               # doctest: +SKIP
    ...     files.write_text(workspace.path("QA", "flags.csv"), flags_csv)
    ...     with files.open(workspace.path("QA", "report.json")) as fh:
    ...         fh.write(report)

    On an exception inside the block nothing is committed and the temporary files are
    removed; on normal exit all files are renamed into place (rolled forward by
    :func:`recover` if the process dies during the renames).
    """
    recover(root, stale_after_s=600.0)
    fs = FileSet(root)
    try:
        yield fs
    except BaseException:
        fs.abort()
        raise
    fs.commit()


def recover(root: str | Path, stale_after_s: float = 0.0) -> list[Path]:
    """Finish a commit that a crash interrupted, and remove leftover temporary files.

    Parameters
    ----------
    root : Path
        The folder of a :class:`FileSet` (its intent record is there).
    stale_after_s : float
        A temporary file whose writer (the pid in its name) is no longer running is
        removed at once; one of a live process (or of unknown origin) only when it
        is older than this.

    Returns
    -------
    list of Path
        The files that were committed by rolling forward.
    """
    root = Path(root)
    done: list[Path] = []
    intent = root / INTENT_NAME
    if intent.is_file():
        try:
            pairs = json.loads(intent.read_text(encoding="utf-8"))["renames"]
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            pairs = []
        for tmp, target in pairs:
            if os.path.exists(tmp):
                os.replace(tmp, target)
                done.append(Path(target))
        intent.unlink()
    if root.is_dir():
        now = time.time()
        for tmp in root.rglob(f".*{_TMP_SUFFIX}"):
            with contextlib.suppress(OSError):
                if not tmp.is_file() or tmp.is_symlink():
                    continue
                if not _writer_alive(tmp) or now - tmp.stat().st_mtime >= stale_after_s:
                    tmp.unlink()
    return done


def _writer_alive(tmp: Path) -> bool:
    """Whether the process that created ``tmp`` (pid in its name) may still be writing it."""
    stem = tmp.name[: -len(_TMP_SUFFIX)]
    pid_part = stem.rsplit(".", 1)[-1].split("-", 1)[0]
    if not pid_part.isdigit():
        return True  # not one of ours, or an older name: leave it to the age rule
    pid = int(pid_part)
    if pid == os.getpid():
        return True  # another thread of this process may be writing it
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read_umask() -> int:
    # os.umask can only be read by setting it: do it once, at import, not per write
    # (worker threads may create files concurrently).
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


#: threads fsyncing the files of a :class:`FileSet` while its writers go on
SYNC_THREADS = 4


def _fsync_and_close(fd: int) -> None:
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically and return the path."""
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and return the path."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)
    return Path(path)
