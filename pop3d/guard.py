"""Run a crash-prone third-party parse (HDF5, ezc3d) in a child process.

C libraries such as HDF5 (through h5py) and ezc3d can crash the whole process
(SIGSEGV, abort) on a corrupt file. :func:`guarded` starts a child interpreter
(``python -m pop3d.guard``) that runs the parsing function and sends the result
back as a pickle, which the parent loads
with pop3d's restricted loader (so the result must be numeric numpy arrays and
plain values); a crash or a hang of the child becomes one
:class:`~pop3d.errors.FormatError` naming the file. A
:class:`~pop3d.errors.Pop3dError` raised in the child is raised again in the
parent with the same message; any other exception becomes a FormatError.

A fresh interpreter, not ``os.fork``: forking a process that has other threads
(the app's decode workers, Qt, VTK, Dask) copies locks that those threads hold,
and the child can wait on them for ever. The child imports only the parser's
module (never the caller's ``__main__``), reads its arguments (JSON) from stdin and
writes the outcome to stdout. Its address space is capped (what it maps + 4
GiB), so a size read from a corrupt file fails fast instead of swapping. Start-up
costs about 0.3-0.6 s per guarded file. Where ``POP3D_GUARD=0`` is set, the parse
runs in-process.
"""

from __future__ import annotations

import importlib
import json
import os
import pickle
import signal
import subprocess
import sys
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


def _child_main() -> None:
    """(child) ``python -m pop3d.guard``: stdin = JSON {module, name, path, args}; stdout = outcome."""
    _limit_memory()
    req = json.loads(sys.stdin.buffer.read())
    func = getattr(importlib.import_module(req["module"]), req["name"])
    sys.stdout.buffer.write(_outcome(func, (Path(req["path"]), *req["args"])))
    sys.stdout.buffer.flush()


def _child_env() -> dict:
    """The parent's environment and import path, so the child imports the same modules."""
    env = dict(os.environ)
    paths = [p or os.getcwd() for p in sys.path if not p or os.path.isdir(p)]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    return env


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


def guarded(func: Callable, path: str | Path, *args, what: str = "file", timeout_s: float = 60.0):
    """``func(path, *args)`` in a child interpreter; its crash or hang becomes a FormatError.

    Parameters
    ----------
    func : callable
        A module-level function (the child imports it by name). Returns numeric numpy arrays and plain values (tuples, lists, dicts,
        str, numbers); it may raise Pop3dError/FormatError.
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
    # JSON, not a pickle: the request needs only names, the path and plain arguments
    request = json.dumps({"module": func.__module__, "name": func.__qualname__, "path": str(path),
                          "args": list(args)}).encode()
    try:
        child = subprocess.run([sys.executable, "-m", "pop3d.guard"], input=request, capture_output=True,
                               timeout=timeout_s, env=_child_env(), check=False)
    except subprocess.TimeoutExpired:
        raise FormatError(path, f"the {what} parser ran past {timeout_s:g} s and was stopped; "
                                "the file may be corrupt") from None
    data = child.stdout
    if child.returncode != 0 or not data:
        if child.returncode < 0:
            raise FormatError(path, f"the {what} parser crashed ({_signal_name(child.returncode)}) "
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


if __name__ == "__main__":  # the child interpreter of guarded()
    _child_main()
