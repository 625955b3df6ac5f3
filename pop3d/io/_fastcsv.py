"""Fast CSV encoding of numeric tables in the published layout (numpy only).

printf-style formatting (``np.savetxt``, pandas ``to_csv``) handles about a
million numbers a second; a 36k-frame, 10-bird sequence has ~120 million.
Here every number is turned into fixed-point digits by integer arithmetic on
whole blocks, written into a byte matrix, and the unwanted leading zeros, plus
signs and NaN fields are dropped with one boolean mask, so each block is a
handful of vectorised passes. The text equals ``"%.{d}f"`` formatting, with NaN
as an empty field (pandas ``to_csv`` style); ``-0.000000`` is written ``0.000000``.

The common case, 6 decimals and integer parts below a million, is packed a whole
field at a time (:func:`_encode_packed`): each number becomes two little-endian
64-bit words (sign and 6 integer digits; point, 6 fraction digits and comma) built
from a 1000-entry table of 3-digit groups, with a keep-mask made the same way, so
a block costs a few passes over (n, K) arrays instead of one per digit.
"""

from __future__ import annotations

import numpy as np


__all__ = ["encode_rows"]

_LIMIT = 2.0e9  # integer part must fit int32
_U8 = np.dtype("<u8")
#: ASCII of 000 ... 999, first digit in the lowest byte
_T3 = np.array([sum(ord(ch) << (8 * k) for k, ch in enumerate(f"{i:03d}")) for i in range(1000)], _U8)


def _keep(bytes_kept) -> int:
    return sum(1 << (8 * k) for k in bytes_kept)


#: keep-masks of a number's integer word [pad, '-', 6 digits] by ``8 * neg + digits``
_KEEP_IP = np.array([_keep(([1] if neg else []) + list(range(8 - nd, 8))) if nd else 0
                     for neg in (0, 1) for nd in range(8)], _U8)
#: keep-masks of an integer column's word ['-', 6 digits, ','] by ``8 * neg + digits``
_KEEP_COL = np.array([_keep(([0] if neg else []) + list(range(7 - nd, 8))) if nd else 0
                      for neg in (0, 1) for nd in range(8)], _U8)


def _digits(a, out):
    """Write the ASCII digits of non-negative int32 ``a`` (...) into ``out`` (..., n) uint8, zero-padded.

    int32 floor division by a constant is vectorised by numpy (libdivide); the
    remainder is taken as ``a - 10 q`` (``%`` is several times slower).
    """
    q = a
    for j in range(out.shape[-1] - 1, -1, -1):
        q10 = q // 10
        out[..., j] = q - q10 * 10
        q = q10
    out += 48


def _prepare(values, decimals):
    """Integer and fraction parts, digit counts and field width of one block of values (n, K)."""
    nan = ~np.isfinite(values)
    v = np.where(nan, 0.0, values)
    scale = 10.0**decimals
    av = np.abs(v)
    if av.size and av.max() >= _LIMIT:
        raise ValueError(f"value {av.max():g} too large for fixed-point CSV output")
    af = np.rint(av * scale)  # exact integers in float64 (< 2e15)
    ipf = np.floor(af / scale)
    fp = (af - ipf * scale).astype(np.int32)
    ip = ipf.astype(np.int32)
    nd = np.ones(ip.shape, np.int8)
    top = int(ip.max()) if ip.size else 0
    p = 10
    while p <= top:
        nd += ip >= p
        p *= 10
    D = int(nd.max()) if nd.size else 1
    width = 1 + D + (1 + decimals if decimals else 0) + 1
    return {"nan": nan, "neg": (v < 0) & (af > 0), "ip": ip, "fp": fp, "nd": nd, "D": D, "W": width,
            "decimals": decimals}


def _fill(pr, buf, mask):
    """Write one prepared block into (n, K, W) views of the row buffer and its keep-mask."""
    D, W, dec = pr["D"], pr["W"], pr["decimals"]
    buf[..., 0] = ord("-")
    mask[..., 0] = pr["neg"]
    _digits(pr["ip"], buf[..., 1:1 + D])
    mask[..., 1:1 + D] = np.arange(D, dtype=np.int8) >= (D - pr["nd"])[..., None]
    if dec:
        buf[..., 1 + D] = ord(".")
        _digits(pr["fp"], buf[..., 2 + D:W - 1])
        mask[..., 1 + D:] = True
    buf[..., W - 1] = ord(",")
    mask[..., W - 1] = True
    mask[pr["nan"], :W - 1] = False


def encode_rows(values, decimals: int = 6, int_columns=None) -> bytes:
    """Encode rows as CSV text.

    Parameters
    ----------
    values : (n, K) float64, NaN -> empty field
    decimals : int, digits after the point
    int_columns : (n, J) int64, optional, written first, as integers

    Returns
    -------
    bytes, n lines ending in ``\\n``
    """
    values = np.asarray(values, np.float64)
    if values.size and np.nanmax(np.abs(np.where(np.isfinite(values), values, 0.0))) >= _LIMIT:
        return _encode_slow(values, decimals, int_columns)
    parts = []
    if int_columns is not None:
        parts.append(_prepare(np.asarray(int_columns, np.float64), 0))
    parts.append(_prepare(values, decimals))
    if decimals == 6 and all(pr["D"] <= 6 for pr in parts) and values.shape[1]:
        return _encode_packed(parts[-1], parts[0] if len(parts) == 2 else None)
    return _encode_digits(parts, len(values))


def _encode_packed(pr, ints):
    """Rows of 6-decimal numbers (integer parts < 1e6) and integer columns (< 1e6), as packed words."""
    n, K = pr["ip"].shape
    J = 0 if ints is None else ints["ip"].shape[1]
    words = np.empty((n, J + 2 * K), _U8)
    keep = np.empty((n, J + 2 * K), _U8)
    if J:
        words[:, :J] = _pack(ints["ip"], 8, 0x2C00_0000_0000_002D)  # '-', 6 digits, ','
        keep[:, :J] = _KEEP_COL[ints["nd"] + 8 * ints["neg"]]
    wv, kv = words[:, J:].reshape(n, K, 2), keep[:, J:].reshape(n, K, 2)
    wv[..., 0] = _pack(pr["ip"], 16, 0x2D30)  # pad, '-', 6 digits
    wv[..., 1] = _pack(pr["fp"], 8, 0x2C00_0000_0000_002E)  # '.', 6 digits, ','
    mask = _KEEP_IP[pr["nd"] + 8 * pr["neg"]]
    mask[pr["nan"]] = 0
    kv[..., 0] = mask
    mask.fill(0x0101_0101_0101_0101)
    mask[pr["nan"]] = 1 << 56
    kv[..., 1] = mask
    raw = words.view(np.uint8).reshape(n, -1)
    raw[:, -1] = ord("\n")  # the last field's comma
    return raw[keep.view(np.uint8).reshape(n, -1).view(bool)].tobytes()


def _pack(a, shift: int, fixed: int):
    """(...) uint64 words: the 6 digits of int32 ``a`` (< 1e6) from byte ``shift // 8`` on, OR ``fixed``."""
    hi = a // 1000
    lo = a - hi * 1000
    out = _T3[hi]
    out <<= np.uint64(shift)
    low = _T3[lo]
    low <<= np.uint64(shift + 24)
    out |= low
    out |= np.uint64(fixed)
    return out


def _encode_digits(parts, n):
    """Rows written digit by digit into a byte matrix (any decimals, integer parts < 2e9)."""
    widths = [pr["ip"].shape[1] * pr["W"] for pr in parts]
    buf = np.empty((n, sum(widths)), np.uint8)
    mask = np.empty((n, sum(widths)), bool)
    off = 0
    for pr, w in zip(parts, widths):
        shape = (n, pr["ip"].shape[1], pr["W"])
        _fill(pr, buf[:, off:off + w].reshape(shape), mask[:, off:off + w].reshape(shape))
        off += w
    buf[:, -1] = ord("\n")
    mask[:, -1] = True
    return buf[mask].tobytes()


def _encode_slow(values, decimals, int_columns):
    """printf fallback for blocks with huge values (e.g. points near a camera's plane)."""
    fmt = f"%.{decimals}f"
    negzero = "-" + fmt % 0.0

    def cell(x):
        if x != x or x in (np.inf, -np.inf):
            return ""
        text = fmt % x
        return text[1:] if text == negzero else text

    ints = np.zeros((len(values), 0), np.int64) if int_columns is None else np.asarray(int_columns, np.int64)
    lines = []
    for irow, row in zip(ints.tolist(), values.tolist()):
        lines.append(",".join([str(i) for i in irow] + [cell(x) for x in row]))
    return ("\n".join(lines) + "\n").encode()
