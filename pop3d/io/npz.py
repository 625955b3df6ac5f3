"""Reading ``.npz`` archives fast and without unpickling.

``np.load`` reads a member of an npz through :class:`zipfile.ZipExtFile`: in small chunks,
each checked against the CRC and copied again into the array. A 609 MB propagation file of a
36,000-frame, 10-bird sequence took 2.6 s that way, most of the app's time to its first frame.
pop3d writes its npz files uncompressed (``np.savez``), so :func:`load_npz` reads a stored
member straight into its array with one ``readinto`` and checks the member's CRC-32 over the
same bytes (``zlib.crc32``); a compressed member goes through ``np.load``'s own reader.
Either way object arrays are refused (nothing is unpickled) and errors name the file.

:func:`map_npz` maps the large stored members instead (``np.memmap``, copy-on-write: only the
pages a view touches are read, so the app's first frame does not wait for a 609 MB file on a
cold disk) and leaves their CRC-32 to :meth:`MappedNpz.verify`, which the caller runs later
(the app: on its loader thread). What is checked when: at open, the zip directory, every
member's local header and ``.npy`` header (shape, dtype, no object arrays), that each member's
bytes lie inside the file, and the CRC-32 of the small members; in :meth:`MappedNpz.verify`,
the CRC-32 of the mapped members, read from the file opened at the start (the same inode as
the mapping, even when the file has been replaced since; not from the mapping, whose pages
this process may have edited). pop3d replaces its files by rename, so a mapped file is
never truncated under the mapping by pop3d itself.
"""

from __future__ import annotations

import os
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import FormatError

__all__ = ["load_npz", "map_npz", "MappedNpz"]

#: members of at least this many bytes are mapped by :func:`map_npz` (smaller ones are read)
MAP_MIN_BYTES = 1 << 16
_CRC_CHUNK = 1 << 24  # 16 MiB per zlib.crc32 call (it releases the GIL): a cancel is seen within one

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


@dataclass
class MappedNpz:
    """The arrays of an npz opened by :func:`map_npz`, and the CRC checks still to run.

    Attributes
    ----------
    path : Path
    arrays : dict of str to ndarray
        By member name without ``.npy``; the large stored members are copy-on-write
        ``np.memmap`` views (writing to them changes this process's copy, never the file).
    """

    path: Path
    arrays: dict[str, np.ndarray]
    _pending: list[tuple[str, int, int, int]] = field(default_factory=list, repr=False)  # name, at, bytes, CRC
    _file: Any = field(default=None, repr=False)  # the file the arrays were mapped from, for verify

    @property
    def unchecked(self) -> list[str]:
        """Members whose CRC-32 :meth:`verify` has yet to check."""
        return [name for name, *_ in self._pending]

    def verify(self, cancelled: Callable[[], bool] | None = None) -> bool:
        """Check the CRC-32 of the mapped members (reads them: 0.2-2 s for 609 MB, GIL released).

        Returns False when ``cancelled()`` became true first (the rest stay unchecked).

        Raises
        ------
        FormatError
            ``<file>: <member>.npy: CRC-32 mismatch (the file is damaged)``.
        """
        try:
            return self._check_pending(cancelled)
        except (FormatError, OSError) as exc:
            self._file.close()
            if isinstance(exc, FormatError):
                raise
            raise FormatError(self.path, f"not checked: {exc}") from None

    def _check_pending(self, cancelled: Callable[[], bool] | None) -> bool:
        buf = bytearray(_CRC_CHUNK) if self._pending else bytearray()
        while self._pending:
            name, start, size, expected = self._pending[0]
            crc = 0
            for at in range(start, start + size, _CRC_CHUNK):
                if cancelled is not None and cancelled():
                    return False
                n = os.preadv(self._file.fileno(), [buf], at)  # the GIL is released while it reads
                want = min(_CRC_CHUNK, start + size - at)
                if n < want:
                    raise FormatError(self.path, f"{name}.npy: truncated (the file was cut since it was opened)")
                crc = zlib.crc32(memoryview(buf)[:want], crc)
            if crc != expected:
                raise FormatError(self.path, f"{name}.npy: CRC-32 mismatch (the file is damaged)")
            self._pending.pop(0)
        self._file.close()
        return True


def map_npz(path: str | Path, min_bytes: int = MAP_MIN_BYTES) -> MappedNpz:
    """:func:`load_npz` with the stored members of ``min_bytes`` or more memory-mapped, their
    CRC-32 left to :meth:`MappedNpz.verify` (see the module docstring for what is checked when).

    Raises
    ------
    FormatError
        As :func:`load_npz`, for everything but the mapped members' CRC; also a member whose
        bytes reach past the end of the file (it would crash the process when touched).
    """
    path = Path(path)
    fh = open(path, "rb")  # one open file for the directory, the maps and the later CRC check
    out = MappedNpz(path, {}, _file=fh)
    try:
        with zipfile.ZipFile(fh) as zf:
            size = os.fstat(fh.fileno()).st_size
            for info in zf.infolist():
                if info.filename.endswith(".npy"):
                    out.arrays[info.filename[:-4]] = _member(zf, fh, info, path, (min_bytes, size, out._pending))
    except zipfile.BadZipFile as exc:
        fh.close()
        raise FormatError(path, f"unreadable npz archive ({exc})") from None
    except BaseException:
        fh.close()
        raise
    if not out._pending:
        fh.close()
    return out


def _member(zf: zipfile.ZipFile, fh, info: zipfile.ZipInfo, path: Path, mapping=None) -> np.ndarray:
    """One member's array; ``mapping`` = (min_bytes, file size, pending list): map a large stored
    member (its CRC job appended to the list) instead of reading it."""
    if info.compress_type != zipfile.ZIP_STORED or info.flag_bits & 0x1:
        with zf.open(info) as member:
            return _checked(path, info, lambda: np.lib.format.read_array(member, allow_pickle=False))
    start, header, (shape, fortran, dtype) = _stored_header(fh, info, path)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if info.file_size - header != nbytes:
        raise FormatError(path, f"{info.filename}: {info.file_size - header} data bytes for a "
                                f"{'x'.join(map(str, shape))} {dtype} array ({nbytes})")
    if mapping is not None and nbytes >= mapping[0] and nbytes:
        if start + info.file_size > mapping[1]:
            raise FormatError(path, f"{info.filename}: truncated (the file ends inside it)")
        mapping[2].append((info.filename[:-4], start, info.file_size, info.CRC))  # CRC over header + data
        return np.memmap(fh, dtype, "c", start + header, shape, "F" if fortran else "C")
    arr = np.empty(shape, dtype, order="F" if fortran else "C")
    data = _bytes_of(arr) if arr.size else memoryview(b"")  # a view; numpy arrays are buffers
    if arr.size and fh.readinto(data) != arr.nbytes:
        raise FormatError(path, f"{info.filename}: truncated")
    fh.seek(start)
    crc = zlib.crc32(data, zlib.crc32(fh.read(header)))
    if crc != info.CRC:
        raise FormatError(path, f"{info.filename}: CRC-32 mismatch (the file is damaged)")
    return arr


def _stored_header(fh, info: zipfile.ZipInfo, path: Path):
    """(offset of the member's bytes, length of its .npy header, (shape, fortran, dtype)); fh after the header."""
    raw = b""
    if info.header_offset >= 0:  # negative: the zip directory does not fit the file (cut or spliced)
        fh.seek(info.header_offset)
        raw = fh.read(_LOCAL_HEADER.size)
    if len(raw) != _LOCAL_HEADER.size:
        raise FormatError(path, f"{info.filename}: the zip directory points outside the file (truncated?)")
    signature, n_name, n_extra = _LOCAL_HEADER.unpack(raw)
    if signature != b"PK\x03\x04":
        raise FormatError(path, f"{info.filename}: bad local zip header")
    start = info.header_offset + _LOCAL_HEADER.size + n_name + n_extra
    fh.seek(start)
    parsed = _checked(path, info, lambda: _npy_header(fh))
    return start, fh.tell() - start, parsed


def _bytes_of(arr: np.ndarray) -> memoryview:
    """The array's bytes in memory order, without a copy (C or Fortran contiguous)."""
    flat: Any = arr.reshape(-1, order="A")
    return memoryview(flat).cast("B")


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
