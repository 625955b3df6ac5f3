"""Run a crash-prone third-party parse (HDF5, ezc3d) in a child process.

C libraries such as HDF5 (through h5py) and ezc3d can crash the whole process
(SIGSEGV, abort) on a corrupt file. :func:`guarded` forks a child that runs the
parsing function and sends the result back as a pickle, which the parent loads
with pop3d's restricted loader (so the result must be numeric numpy arrays and
plain values); a crash or a hang of the child becomes one
:class:`~pop3d.errors.FormatError` naming the file. A
:class:`~pop3d.errors.Pop3dError` raised in the child is raised again in the
parent with the same message; any other exception becomes a FormatError.

A plain ``os.fork`` (no multiprocessing): nothing is re-imported, the child
never runs the caller's ``__main__`` again, and it exits with ``os._exit``. The
child's address space is capped (what it maps + 4 GiB), so a size read from a
corrupt file fails fast instead of swapping.
Where there is no fork (Windows) or ``POP3D_GUARD=0`` is set, the parse runs
in-process.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import time
from pathlib import Path
from typing import Callable

from .errors import FormatError, Pop3dError, SpeciesError, UnsafePickleError
from .pickles import loads_pickle

__all__ = ["guarded"]

_FORMAT_ERRORS = {c.__name__: c for c in (FormatError, UnsafePickleError, SpeciesError)}


def _split(exc: FormatError) -> tuple:
    """(path, bare message, line, column) of a FormatError, to rebuild it in the parent."""
    prefix = str(FormatError(exc.path, "", exc.line, exc.column))
    text = str(exc)
    return (str(exc.path) if exc.path else None,
            text[len(prefix):] if text.startswith(prefix) else text, exc.line, exc.column)


def _outcome(func, args) -> bytes:
    """(child) The pickled outcome of ``func(*args)``: ("ok", value) or an error tuple."""
    try:
        out = ("ok", func(*args))
    except FormatError as exc:
        out = ("format", (type(exc).__name__ if type(exc).__name__ in _FORMAT_ERRORS else "FormatError",
                          *_split(exc)))
    except Pop3dError as exc:
        out = ("pop3d", str(exc))
    except Exception as exc:  # noqa: BLE001 - reported to the parent as a format error
        out = ("other", f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    try:
        return pickle.dumps(out, protocol=4)
    except Exception as exc:  # noqa: BLE001
        return pickle.dumps(("other", f"unpicklable result ({type(exc).__name__})"), protocol=4)


_EXTRA_MEMORY = 4 << 30  #: address space a parse may add (bytes): a corrupt size fails fast


def _limit_memory() -> None:
    """(child) Cap the address space at what the process maps now + 4 GiB (Linux)."""
    try:
        import resource

        with open("/proc/self/statm") as fh:
            mapped = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        limit = mapped + _EXTRA_MEMORY
        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        if hard == resource.RLIM_INFINITY or limit < hard:
            resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    except (OSError, ValueError, ImportError):
        pass  # no /proc or no limit: the timeout still applies


def _run_child(func, args, fd: int) -> None:
    """(child) Run, write the outcome to ``fd``, exit without cleanup handlers."""
    try:
        _limit_memory()
        data = _outcome(func, args)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os._exit(0)


def _collect(fd: int, pid: int, timeout_s: float) -> tuple[bytes | None, int, bool]:
    """(parent) Read the child's bytes until EOF or the deadline; (data, wait status, killed)."""
    chunks, deadline, killed = [], time.monotonic() + timeout_s, False
    poller = select.poll()  # not select.select: no FD_SETSIZE limit in processes with many files
    poller.register(fd, select.POLLIN | select.POLLHUP)
    try:
        while True:
            left = deadline - time.monotonic()
            ready = poller.poll(max(left, 0) * 1000) if left > 0 else []
            if not ready:
                os.kill(pid, signal.SIGKILL)
                killed = True
                break
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(fd)
        _, status = os.waitpid(pid, 0)
    data = b"".join(chunks)
    ok = not killed and os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0 and data
    return (data if ok else None), status, killed


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


def guarded(func: Callable, path, *args, what: str = "file", timeout_s: float = 60.0):
    """``func(path, *args)`` in a forked child process; its crash becomes a FormatError.

    Parameters
    ----------
    func : callable
        Returns numeric numpy arrays and plain values (tuples, lists, dicts,
        str, numbers); it may raise Pop3dError/FormatError.
    path : str or Path
        The file being parsed (named in errors).
    what : str
        The kind of file, for the message ("HDF5 file", "C3D file").
    timeout_s : float
        A parse running longer is killed and reported.
    """
    path = Path(path)
    if not hasattr(os, "fork") or not hasattr(select, "poll") or os.environ.get("POP3D_GUARD", "1") == "0":
        return func(path, *args)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(r)
        _run_child(func, (path, *args), w)
    os.close(w)
    data, status, killed = _collect(r, pid, timeout_s)
    if data is None:
        if killed:
            raise FormatError(path, f"the {what} parser ran past {timeout_s:g} s and was stopped; "
                                    "the file may be corrupt")
        if os.WIFSIGNALED(status):
            raise FormatError(path, f"the {what} parser crashed ({_signal_name(-os.WTERMSIG(status))}) "
                                    "on this file; it is corrupt")
        raise FormatError(path, f"the {what} parser stopped without a result; the file may be corrupt")
    kind, value = loads_pickle(data, f"{path} (parse result)")
    if kind == "ok":
        return value
    if kind == "format":
        cls, p, msg, line, column = value
        raise _FORMAT_ERRORS.get(cls, FormatError)(p, msg, line=line, column=column)
    if kind == "pop3d":
        raise Pop3dError(value)
    raise FormatError(path, f"cannot read this {what} ({value}); it may be corrupt")
