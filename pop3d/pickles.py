"""Safe reading and numpy-1-compatible writing of the dataset's calibration pickles.

The published ``CalibrationInfo/*.p`` files are plain pickles of numpy arrays in
tuples. Unpickling untrusted data with :mod:`pickle` can run arbitrary code, and
even numpy's own constructors can build an object array whose pointers come from
the file (a segfault, or worse). :func:`load_pickle` therefore runs a restricted
unpickler (the pure-Python opcode loop, with the dangerous opcodes replaced) that
admits only:

* plain values: tuples, lists, dicts, sets, strings, bytes, numbers, ``None``;
* numpy arrays through numpy's reconstruction path: ``_reconstruct(ndarray, (0,), b"b")``
  followed by the standard state ``(1, shape, dtype, fortran, raw bytes)``, or
  ``_frombuffer(bytes, dtype, shape, order)`` (protocol 5), with the byte count
  matching the shape;
* numpy scalars ``scalar(dtype, raw bytes)``;
* dtypes of numeric kinds only (bool, int, uint, float, complex) built from a
  type code with numpy's standard state tuple (no object flag, no fields);

under both the numpy 1 ``numpy.core`` and numpy 2 ``numpy._core`` names.
Object dtypes, direct ``ndarray(shape, dtype, buffer)`` calls, tampered dtype
state, any other global, ``NEWOBJ``/``INST``/``OBJ`` and persistent ids are
refused with a one-line :class:`~pop3d.errors.UnsafePickleError` before they run.
``plain=True`` (used for PyTables attributes) admits plain values only.

:func:`dump_pickle` writes protocol-3 pickles whose globals use the numpy 1 names,
so readers on numpy 1 (the dataset's own environment) and numpy 2 both load them.
"""

from __future__ import annotations

import codecs
import io
import math
import pickle
import pickletools
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import write_bytes
from .errors import FormatError, UnsafePickleError

__all__ = ["load_pickle", "loads_pickle", "dump_pickle", "dumps_pickle"]

_KINDS = frozenset("biufc")  # bool, int, uint, float, complex
_BYTE_ORDERS = frozenset("<>|=")
_MAX_DIMS = 32


class _Refused(Exception):
    """Internal: a pickle asked for something the restricted loader does not admit."""


def _numeric_dtype(dt) -> np.dtype:
    """``dt`` if it is a plain numeric numpy dtype, else refuse."""
    if not isinstance(dt, np.dtype):
        raise _Refused(f"expected a numpy dtype, got {type(dt).__name__}")
    if dt.kind not in _KINDS or dt.hasobject or dt.fields is not None or dt.subdtype is not None:
        raise _Refused(f"dtype {dt.str!r} (kind {dt.kind!r}) is not numeric")
    if dt.flags != 0 or dt.itemsize != np.dtype(dt.str).itemsize:
        raise _Refused(f"dtype {dt.str!r} has tampered state (flags {dt.flags})")
    return dt


def _n_bytes(shape, dt: np.dtype) -> int:
    if (not isinstance(shape, tuple) or len(shape) > _MAX_DIMS
            or not all(type(n) is int and n >= 0 for n in shape)):
        raise _Refused(f"array shape {shape!r} is not a tuple of non-negative ints")
    return math.prod(shape) * dt.itemsize


def _raw(data) -> bytes:
    if isinstance(data, pickle.PickleBuffer):
        data = bytes(data.raw())
    if not isinstance(data, (bytes, bytearray)):
        raise _Refused(f"array data must be raw bytes, got {type(data).__name__}")
    return bytes(data)


def _reconstruct(cls, shape, typecode):
    if cls is not np.ndarray or shape != (0,) or typecode not in (b"b", "b"):
        raise _Refused("_reconstruct is admitted only as _reconstruct(ndarray, (0,), b'b')")
    return np.ndarray((0,), np.uint8)


def _frombuffer(buf, dt, shape, order):
    dt = _numeric_dtype(dt)
    data = _raw(buf)
    if order not in ("C", "F") or len(data) != _n_bytes(shape, dt):
        raise _Refused(f"_frombuffer: {len(data)} bytes do not fill shape {shape!r} of {dt.str}")
    return np.frombuffer(data, dtype=dt).reshape(shape, order=order).copy(order=order)


def _scalar(dt, data):
    dt = _numeric_dtype(dt)
    data = _raw(data)
    if len(data) != dt.itemsize:
        raise _Refused(f"numpy scalar of {dt.str} with {len(data)} bytes")
    return np.frombuffer(data, dtype=dt)[0]


def _dtype(code, align=False, copy=True):
    if (not isinstance(code, str) or len(code) > 8 or align not in (0, 1)
            or copy not in (0, 1)):
        raise _Refused(f"dtype({code!r}, ...) is not a numeric type code")
    try:
        dt = np.dtype(code)
    except TypeError:
        raise _Refused(f"dtype type code {code!r} is not numeric") from None
    _numeric_dtype(dt)
    return np.dtype(code, False, True)  # a copy: the BUILD that follows never touches numpy's own


def _encode(text, encoding="latin1"):
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise _Refused("_codecs.encode is admitted only for latin1 text (protocol-2 bytes)")
    return codecs.encode(text, "latin1")


_CALLABLES = {_reconstruct, _frombuffer, _scalar, _dtype, _encode}


def _globals() -> dict[tuple[str, str], object]:
    allowed = {("_codecs", "encode"): _encode, ("numpy", "ndarray"): np.ndarray,
               ("numpy", "dtype"): _dtype}
    for mod in ("numpy.core", "numpy._core"):
        allowed[(f"{mod}.multiarray", "_reconstruct")] = _reconstruct
        allowed[(f"{mod}.multiarray", "scalar")] = _scalar
        allowed[(f"{mod}.numeric", "_frombuffer")] = _frombuffer
    return allowed


_NUMPY = _globals()


def _build_array(arr: np.ndarray, state) -> None:
    """Apply ndarray state ``(1, shape, dtype, fortran, raw bytes)`` after checking it."""
    if not isinstance(state, tuple) or len(state) != 5 or state[0] != 1:
        raise _Refused("array state is not (1, shape, dtype, fortran, data)")
    _, shape, dt, fortran, data = state
    dt = _numeric_dtype(dt)
    data = _raw(data)
    if fortran not in (0, 1) or len(data) != _n_bytes(shape, dt):
        raise _Refused(f"array state: {len(data)} bytes do not fill shape {shape!r} of {dt.str}")
    arr.__setstate__((1, shape, dt, bool(fortran), data))


def _build_dtype(dt: np.dtype, state) -> None:
    """Apply the standard dtype state ``(3, byteorder, None, None, None, -1, -1, 0)``."""
    if (not isinstance(state, tuple) or len(state) != 8 or state[0] != 3
            or state[1] not in _BYTE_ORDERS or state[2:5] != (None, None, None)
            or state[5:] != (-1, -1, 0)):
        raise _Refused(f"dtype state {state!r} is not the standard state of a numeric dtype")
    dt.__setstate__(state)
    _numeric_dtype(dt)


class _RestrictedUnpickler(pickle._Unpickler):  # the pure-Python loop: opcodes can be replaced
    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, fh, source: str, plain: bool = False):
        super().__init__(fh)
        self._source = source
        self._allowed = {} if plain else _NUMPY

    def find_class(self, module: str, name: str):
        try:
            return self._allowed[(module, name)]
        except KeyError:
            raise _Refused(f"refused to load {module}.{name}") from None

    def persistent_load(self, pid):
        raise _Refused("refused a persistent id")

    def _load_reduce(self):
        args = self.stack.pop()
        func = self.stack[-1]
        if not any(func is f for f in _CALLABLES) or not isinstance(args, tuple):
            raise _Refused(f"refused to call {getattr(func, '__name__', type(func).__name__)}")
        self.stack[-1] = func(*args)

    def _load_build(self):
        state = self.stack.pop()
        inst = self.stack[-1]
        if type(inst) is np.ndarray:
            _build_array(inst, state)
        elif isinstance(inst, np.dtype):
            _build_dtype(inst, state)
        else:
            raise _Refused(f"refused to set the state of a {type(inst).__name__}")

    def _load_refused(self):
        raise _Refused("refused an object-construction opcode (NEWOBJ/INST/OBJ)")

    dispatch[pickle.REDUCE[0]] = _load_reduce
    dispatch[pickle.BUILD[0]] = _load_build
    for _op in (pickle.NEWOBJ, pickle.NEWOBJ_EX, pickle.INST, pickle.OBJ):
        dispatch[_op[0]] = _load_refused
    del _op


def _check_result(obj, source: str):
    """Every array in the result must be a finished numeric ndarray."""
    stack, seen = [obj], set()
    while stack:
        o = stack.pop()
        if id(o) in seen:
            continue
        seen.add(id(o))
        if isinstance(o, (list, tuple, set, frozenset)):
            stack.extend(o)
        elif isinstance(o, dict):
            stack.extend(o.keys())
            stack.extend(o.values())
        elif isinstance(o, np.ndarray):
            _numeric_dtype(o.dtype)
        elif isinstance(o, np.dtype):
            _numeric_dtype(o)
        elif not isinstance(o, (str, bytes, bytearray, int, float, complex, bool, type(None),
                                np.generic)) or o is np.ndarray:
            raise _Refused(f"refused a {type(o).__name__} in the result")
    return obj


def loads_pickle(data: bytes, source: str = "<bytes>", plain: bool = False):
    """Restricted unpickling of bytes (see :func:`load_pickle`).

    Parameters
    ----------
    data : bytes
    source : str
        File (and field) named in errors.
    plain : bool
        Admit plain values only (no numpy), as in PyTables attributes.
    """
    what = "pickled attribute" if plain else "calibration pickle"
    try:
        return _check_result(_RestrictedUnpickler(io.BytesIO(data), source, plain).load(), source)
    except _Refused as exc:
        raise UnsafePickleError(source, f"{exc}: only numeric numpy arrays and plain values are "
                                        f"allowed in a {what}") from None
    except RecursionError:
        raise FormatError(source, "not a readable pickle (nested too deeply)") from None
    except Exception as exc:  # truncated or corrupt data
        msg = str(exc).splitlines()[0] if str(exc) else ""
        raise FormatError(source, f"not a readable pickle ({type(exc).__name__}: {msg})") from None


def load_pickle(path: str | Path) -> Any:
    """Load a calibration or sync pickle safely.

    Raises
    ------
    UnsafePickleError
        The pickle references anything but numeric numpy arrays, dtypes, scalars and plain values.
    FormatError
        The file is missing, truncated or not a pickle.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except IsADirectoryError:
        raise FormatError(path, "is a folder, not a pickle") from None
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


def dump_pickle(obj: object, path: str | Path) -> Path:
    """Write ``obj`` atomically as a numpy-1-readable pickle."""
    return write_bytes(path, dumps_pickle(obj))
