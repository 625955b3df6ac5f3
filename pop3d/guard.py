"""Run a crash-prone third-party parse (HDF5, ezc3d) in a child process.

C libraries such as HDF5 (through h5py) and ezc3d can crash the whole process
(SIGSEGV, abort) on a corrupt file. :func:`guarded` runs a parsing function in a
child forked from a small fork server (safe with threads, as in the app), sends
the result back as a pickle that the parent loads with pop3d's restricted
loader (so the result must be numeric numpy arrays and plain values), and turns
a crash or a hang into one :class:`~pop3d.errors.FormatError` naming the file.
A :class:`~pop3d.errors.Pop3dError` raised in the child is raised again in the
parent with the same message; any other exception becomes a FormatError too.

``POP3D_GUARD=0`` in the environment runs the parse in-process (debugging).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
from pathlib import Path
from typing import Callable

from .errors import FormatError, Pop3dError, SpeciesError, UnsafePickleError
from .pickles import loads_pickle

__all__ = ["guarded"]

_FORMAT_ERRORS = {c.__name__: c for c in (FormatError, UnsafePickleError, SpeciesError)}
_PRELOAD = ["numpy", "h5py", "pop3d.guard", "pop3d.io.h5tables"]  # imported once by the fork server
_CTX = None


def _context():
    global _CTX
    if _CTX is None:
        if "forkserver" in mp.get_all_start_methods():
            _CTX = mp.get_context("forkserver")
            _CTX.set_forkserver_preload(_PRELOAD)
        else:  # Windows: no fork
            _CTX = mp.get_context("spawn")
    return _CTX


def _split(exc: FormatError) -> tuple:
    """(path, bare message, line, column) of a FormatError, to rebuild it in the parent."""
    prefix = str(FormatError(exc.path, "", exc.line, exc.column))
    text = str(exc)
    return (str(exc.path) if exc.path else None,
            text[len(prefix):] if text.startswith(prefix) else text, exc.line, exc.column)


def _child(conn, func, args) -> None:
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
        data = pickle.dumps(out, protocol=4)
    except Exception as exc:  # noqa: BLE001
        data = pickle.dumps(("other", f"unpicklable result ({exc})"), protocol=4)
    conn.send_bytes(data)
    conn.close()


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


def guarded(func: Callable, path, *args, what: str = "file", timeout_s: float = 120.0):
    """``func(path, *args)`` in a child process; its crash becomes a FormatError.

    Parameters
    ----------
    func : callable
        A module-level function (importable by name) returning numeric numpy
        arrays and plain values (tuples, lists, dicts, str, numbers).
    path : str or Path
        The file being parsed (named in errors).
    what : str
        The kind of file, for the message ("HDF5 file", "C3D file").
    timeout_s : float
        A parse running longer is killed and reported.
    """
    path = Path(path)
    if os.environ.get("POP3D_GUARD", "1") == "0":
        return func(path, *args)
    ctx = _context()
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, func, (path, *args)), daemon=True)
    proc.start()
    send.close()
    data = None
    try:
        if recv.poll(timeout_s):
            data = recv.recv_bytes()
    except EOFError:  # the child died before sending
        pass
    finally:
        recv.close()
        proc.join(5)
        if proc.is_alive():
            proc.kill()
            proc.join()
    if data is None:
        if proc.exitcode is not None and proc.exitcode < 0 and proc.exitcode != -signal.SIGKILL:
            raise FormatError(path, f"the {what} parser crashed ({_signal_name(proc.exitcode)}) on "
                                    "this file; it is corrupt")
        raise FormatError(path, f"the {what} parser did not finish (ran past {timeout_s:g} s or "
                                "was killed); the file may be corrupt")
    kind, value = loads_pickle(data, f"{path} (parse result)")
    if kind == "ok":
        return value
    if kind == "format":
        cls, p, msg, line, column = value
        raise _FORMAT_ERRORS.get(cls, FormatError)(p, msg, line=line, column=column)
    if kind == "pop3d":
        raise Pop3dError(value)
    raise FormatError(path, f"cannot read this {what} ({value}); it may be corrupt")
