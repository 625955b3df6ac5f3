"""Reading ``.npz`` archives fast and without unpickling.

``np.load`` reads a member of an npz through :class:`zipfile.ZipExtFile`: in small chunks,
each checked against the CRC and copied again into the array. A 609 MB propagation file of a
36,000-frame, 10-bird sequence took 2.6 s that way, most of the app's time to its first frame.
pop3d writes its npz files uncompressed (``np.savez``), so :func:`load_npz` reads a stored
member straight into its array with one ``readinto`` and checks the member's CRC-32 over the
same bytes (``zlib.crc32``); a compressed member goes through ``np.load``'s own reader.
Either way object arrays are refused (nothing is unpickled) and errors name the file.
"""

from __future__ import annotations

import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError

__all__ = ["load_npz"]

_LOCAL_HEADER = struct.Struct("<4s22xHH")  # signature, ..., name length, extra length (30 bytes)


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of the npz at ``path``, by name (the member name without ``.npy``).

    Raises
    ------
    FormatError
        Naming the file and member: not a zip archive, a member that is not a ``.npy`` array,
        an object array (it would need unpickling), a truncated member or a CRC mismatch.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf, open(path, "rb") as fh:
            return {info.filename[:-4]: _member(zf, fh, info, path) for info in zf.infolist()
                    if info.filename.endswith(".npy")}
    except zipfile.BadZipFile as exc:
        raise FormatError(path, f"unreadable npz archive ({exc})") from None


def _member(zf: zipfile.ZipFile, fh, info: zipfile.ZipInfo, path: Path) -> np.ndarray:
    if info.compress_type != zipfile.ZIP_STORED or info.flag_bits & 0x1:
        with zf.open(info) as member:
            return _checked(path, info, lambda: np.lib.format.read_array(member, allow_pickle=False))
    fh.seek(info.header_offset)
    signature, n_name, n_extra = _LOCAL_HEADER.unpack(fh.read(_LOCAL_HEADER.size))
    if signature != b"PK\x03\x04":
        raise FormatError(path, f"{info.filename}: bad local zip header")
    start = info.header_offset + _LOCAL_HEADER.size + n_name + n_extra
    fh.seek(start)
    shape, fortran, dtype = _checked(path, info, lambda: _npy_header(fh))
    header = fh.tell() - start
    arr = np.empty(shape, dtype, order="F" if fortran else "C")
    if info.file_size - header != arr.nbytes:
        raise FormatError(path, f"{info.filename}: {info.file_size - header} data bytes for a "
                                f"{'x'.join(map(str, shape))} {dtype} array ({arr.nbytes})")
    flat: Any = arr.reshape(-1, order="A")  # a view; numpy arrays are buffers (the stubs do not say so)
    data = memoryview(flat).cast("B") if arr.size else memoryview(b"")
    if arr.size and fh.readinto(data) != arr.nbytes:
        raise FormatError(path, f"{info.filename}: truncated")
    fh.seek(start)
    crc = zlib.crc32(data, zlib.crc32(fh.read(header)))
    if crc != info.CRC:
        raise FormatError(path, f"{info.filename}: CRC-32 mismatch (the file is damaged)")
    return arr


def _npy_header(fh):
    version = np.lib.format.read_magic(fh)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, fortran, dtype = read(fh)
    if dtype.hasobject:
        raise ValueError("object arrays are refused (they would need unpickling)")
    return shape, fortran, dtype


def _checked(path: Path, info: zipfile.ZipInfo, read):
    try:
        return read()
    except (ValueError, EOFError, OSError, zlib.error) as exc:
        raise FormatError(path, f"{info.filename}: not a readable array ({exc})") from None
