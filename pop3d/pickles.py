"""Safe reading and numpy-1-compatible writing of the dataset's calibration pickles.

The published ``CalibrationInfo/*.p`` files are plain pickles of numpy arrays in
tuples. Unpickling untrusted data with :mod:`pickle` can run arbitrary code, so
:func:`load_pickle` uses a restricted unpickler that admits only the exact globals
needed to rebuild numpy arrays, dtypes and numpy scalars (under both the numpy 1
``numpy.core`` and numpy 2 ``numpy._core`` names); tuples, lists, dicts, strings
and numbers need no globals. Anything else is refused before it runs.

:func:`dump_pickle` writes protocol-3 pickles whose globals use the numpy 1 names,
so readers on numpy 1 (the dataset's own environment) and numpy 2 both load them.
"""

from __future__ import annotations

import io
import pickle
import pickletools
from pathlib import Path

import numpy as np

from .atomic import write_bytes
from .errors import FormatError, UnsafePickleError

__all__ = ["load_pickle", "loads_pickle", "dump_pickle", "dumps_pickle"]


def _numpy_globals() -> dict[tuple[str, str], object]:
    try:
        from numpy._core import multiarray as ma, numeric as nu
    except ImportError:  # numpy 1
        from numpy.core import multiarray as ma, numeric as nu
    allowed = {}
    for mod in ("numpy.core", "numpy._core"):
        allowed[(f"{mod}.multiarray", "_reconstruct")] = ma._reconstruct
        allowed[(f"{mod}.multiarray", "scalar")] = ma.scalar
        allowed[(f"{mod}.numeric", "_frombuffer")] = nu._frombuffer
    import codecs

    allowed[("_codecs", "encode")] = codecs.encode  # bytes in protocol-2 pickles
    allowed[("numpy", "ndarray")] = np.ndarray
    allowed[("numpy", "dtype")] = np.dtype
    return allowed


_ALLOWED = _numpy_globals()


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, fh, source: str):
        super().__init__(fh)
        self._source = source

    def find_class(self, module: str, name: str):
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise UnsafePickleError(
                self._source, f"refused to load {module}.{name}: only numpy arrays and "
                              "plain containers are allowed in calibration pickles") from None

    def persistent_load(self, pid):
        raise UnsafePickleError(self._source, "refused a persistent id in a calibration pickle")


def loads_pickle(data: bytes, source: str = "<bytes>"):
    """Restricted unpickling of bytes (see :func:`load_pickle`)."""
    try:
        return _RestrictedUnpickler(io.BytesIO(data), source).load()
    except UnsafePickleError:
        raise
    except Exception as exc:  # truncated or corrupt data
        raise FormatError(source, f"not a readable pickle ({type(exc).__name__}: {exc})") from None


def load_pickle(path):
    """Load a calibration or sync pickle safely.

    Raises
    ------
    UnsafePickleError
        The pickle references anything but numpy arrays, dtypes, scalars and plain containers.
    FormatError
        The file is missing, truncated or not a pickle.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    return loads_pickle(data, str(path))


def dumps_pickle(obj) -> bytes:
    """Pickle ``obj`` (protocol 3) with numpy-1 global names."""
    raw = pickle.dumps(obj, protocol=3)  # 3: no framing, text GLOBAL opcodes
    out = bytearray()
    last = 0
    for op, arg, pos in pickletools.genops(raw):
        if op.name == "GLOBAL" and arg.startswith("numpy._core."):
            module, name = arg.split(" ", 1)
            out += raw[last:pos]
            out += b"c" + module.replace("numpy._core", "numpy.core", 1).encode() + b"\n"
            out += name.encode() + b"\n"
            last = pos + 1 + len(module) + 1 + len(name) + 1
    out += raw[last:]
    return bytes(out)


def dump_pickle(obj, path) -> Path:
    """Write ``obj`` atomically as a numpy-1-readable pickle."""
    return write_bytes(path, dumps_pickle(obj))
