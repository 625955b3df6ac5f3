"""JSON text of many numbers at once, byte for byte what ``json.dumps`` writes.

Rows of a JSON array are built as a (rows, width) ``uint8`` character matrix, one
block of columns per field, padded with NUL bytes where a field is shorter than
its block; the pads are dropped when the matrix becomes bytes
(:func:`rows_to_bytes`). Numbers become characters with integer arithmetic:

* :func:`int_chars`: integers, as ``str(int)``;
* :func:`round4_chars`: floats rounded to 4 decimals, as ``repr(round(x, 4))``
  (``python=True``, Python's correctly rounded ``round``) or
  ``repr(float(np.round(x, 4)))`` (``python=False``, numpy's ``rint(x * 1e4) / 1e4``).

A value rounded to 4 decimals is the double nearest to a decimal with at most 4
fractional digits, and no shorter decimal maps to the same double while
``|x| < 1e9``, so its ``repr`` is that decimal with trailing zeros dropped (at
least one fractional digit; ``-0.0`` keeps its sign). Callers check
:func:`representable` first and fall back to ``json.dumps`` otherwise (NaN,
infinities, huge values).
"""

from __future__ import annotations

import numpy as np

__all__ = ["LIMIT", "int_chars", "literal", "representable", "round4_chars", "rounded4",
           "rows_to_bytes", "strings_chars"]

LIMIT = 1e9  #: largest magnitude :func:`round4_chars` writes (a fallback beyond)
_FRAC_POW = np.array([1000, 100, 10, 1], dtype=np.int64)


def representable(values) -> bool:
    """Whether every value is finite and below :data:`LIMIT` in magnitude."""
    v = np.asarray(values, dtype=np.float64)
    return bool(np.isfinite(v).all() and (np.abs(v) < LIMIT).all())


def literal(text: str, shape) -> np.ndarray:
    """``text`` (ASCII) repeated over ``shape``: (*shape, len(text)) uint8."""
    b = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    return np.broadcast_to(b, tuple(shape) + b.shape)


def _table(width: int, pad_leading: bool) -> np.ndarray:
    """(10**width, width) uint8: the digits of 0 .. 10**width - 1, zero-filled, or with
    leading zeros as NUL (``pad_leading``; 0 itself keeps its last digit)."""
    n = np.arange(10 ** width, dtype=np.int64)
    pw = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
    d = ((n[:, None] // pw) % 10 + 48).astype(np.uint8)
    if pad_leading:
        keep = n[:, None] >= pw
        keep[:, -1] = True
        d = np.where(keep, d, 0).astype(np.uint8)
    return d


_FULL, _PAD = _table(4, False), _table(4, True)
_FRAC = _table(4, False)
_FRAC = np.where((np.arange(10000)[:, None] % (10 * _FRAC_POW)) != 0, _FRAC, 0).astype(np.uint8)
_FRAC[:, 0] = _table(4, False)[:, 0]          # the first fractional digit is always written


def _digits(n: np.ndarray) -> np.ndarray:
    """Decimal digits of non-negative int64 ``n`` (...,) -> (..., 4G) uint8, leading zeros as NUL.

    Groups of four digits through lookup tables (``str(n)`` once the NULs are dropped).
    """
    top = int(n.max(initial=0))
    groups = max((len(str(top)) + 3) // 4, 1)
    if groups == 1:
        return _PAD[n]
    out = []
    for k in range(groups - 1, -1, -1):
        g = (n // 10 ** (4 * k)) % 10000
        # zero-filled below a written group; no leading zeros in the top one; empty above
        top = _PAD[g] if k == 0 else np.where((n >= 10 ** (4 * k))[..., None], _PAD[g], 0)
        out.append(np.where((n >= 10 ** (4 * k + 4))[..., None], _FULL[g], top))
    return np.concatenate(out, axis=-1).astype(np.uint8)


def int_chars(values) -> np.ndarray:
    """``str(int(v))`` of integers (...,) as (..., D) uint8 characters (NUL-padded)."""
    n = np.asarray(values, dtype=np.int64)
    neg = n < 0
    d = _digits(np.abs(n))
    if not neg.any():
        return d
    return np.concatenate([np.where(neg, 45, 0).astype(np.uint8)[..., None], d], axis=-1)


def _scaled(v: np.ndarray, python: bool) -> np.ndarray:
    """``v * 1e4`` rounded to an integer as Python's ``round(v, 4)`` or numpy's ``np.round``."""
    y = v * 1e4
    n = np.rint(y)
    if python:
        # rint of the rounded product equals Python's exact half-even rounding except
        # within an ulp or so of a half: those few go through Python's round itself
        near = np.abs(np.abs(y - np.floor(y)) - 0.5) <= 4 * np.spacing(np.abs(y))
        for i in np.flatnonzero(near.ravel()):
            n.flat[i] = np.rint(round(float(v.flat[i]), 4) * 1e4)
    return np.abs(n).astype(np.int64)


def round4_chars(values, python: bool = True) -> np.ndarray:
    """``repr`` of each value rounded to 4 decimals: (...,) -> (..., L) uint8 (NUL-padded).

    Parameters
    ----------
    values : (...,) float64, finite, ``|v| < LIMIT`` (see :func:`representable`)
    python : bool
        Round as Python's ``round(v, 4)`` (True) or numpy's ``np.round(v, 4)``.
    """
    v = np.asarray(values, dtype=np.float64)
    n = _scaled(v, python)
    whole, frac = n // 10000, n % 10000
    sign = np.where(np.signbit(v), 45, 0).astype(np.uint8)[..., None]
    dot = np.full(v.shape + (1,), 46, dtype=np.uint8)
    return np.concatenate([sign, _digits(whole), dot, _FRAC[frac]], axis=-1)


def rounded4(values, python: bool = True) -> np.ndarray:
    """The float64 values :func:`round4_chars` writes (``round(v, 4)`` / ``np.round(v, 4)``)."""
    v = np.asarray(values, dtype=np.float64)
    return np.copysign(_scaled(v, python) / 1e4, v)


def strings_chars(encoded: list[bytes], index) -> np.ndarray:
    """Rows of pre-encoded strings: ``encoded[index]`` as (..., L) uint8 (NUL-padded)."""
    L = max((len(e) for e in encoded), default=0)
    table = np.zeros((len(encoded), max(L, 1)), dtype=np.uint8)
    for i, e in enumerate(encoded):
        table[i, :len(e)] = np.frombuffer(e, dtype=np.uint8)
    return table[np.asarray(index, dtype=np.int64)]


def rows_to_bytes(blocks) -> bytes:
    """Concatenate (rows, w_i) character blocks side by side and drop the NUL pads."""
    m = np.concatenate([np.asarray(b, dtype=np.uint8) for b in blocks], axis=-1)
    return m[m != 0].tobytes()
