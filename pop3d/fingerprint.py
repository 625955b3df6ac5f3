"""What a load read: file fingerprints (size, mtime, content hash).

Every load records the fingerprints of the files it read; every output records the
fingerprints of its inputs; :func:`changed` tells a caller which files changed on
disk since. A fingerprint is equal to another when size and content hash agree
(mtime alone is not trusted: copies and checkouts change it).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["Fingerprint", "fingerprint", "changed", "HASH_LIMIT"]

#: Files larger than this (bytes) are identified by size and mtime only (videos).
HASH_LIMIT = 64 << 20


@dataclass(frozen=True)
class Fingerprint:
    """Identity of one file as it was read.

    Attributes
    ----------
    path : str
        Absolute path.
    size : int
        Bytes; -1 when the file did not exist.
    mtime_ns : int
        Modification time, ns since the epoch; -1 when missing.
    sha256 : str or None
        Content hash (None above :data:`HASH_LIMIT` or when missing).
    """

    path: str
    size: int
    mtime_ns: int
    sha256: str | None

    @property
    def exists(self) -> bool:
        """Whether the file existed when fingerprinted."""
        return self.size >= 0

    def same_content(self, other: Fingerprint) -> bool:
        """Same file content (hash when both have one, else size and mtime)."""
        if self.size != other.size:
            return False
        if self.sha256 is not None and other.sha256 is not None:
            return self.sha256 == other.sha256
        return self.mtime_ns == other.mtime_ns

    def to_dict(self) -> dict:
        """Plain JSON-ready dict (what outputs record as their ``inputs``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Fingerprint:
        """Inverse of :meth:`to_dict`; unknown keys ignored, missing ones -> 'missing file'."""
        sha = d.get("sha256")
        return cls(str(d.get("path", "")), int(d.get("size", -1)), int(d.get("mtime_ns", -1)),
                   sha if isinstance(sha, str) else None)


def fingerprint(path: str | Path, hash_limit: int = HASH_LIMIT) -> Fingerprint:
    """Fingerprint ``path`` now (a missing file gives size -1)."""
    p = Path(os.path.abspath(path))
    try:
        st = p.stat()
    except FileNotFoundError:
        return Fingerprint(str(p), -1, -1, None)
    sha = None
    if st.st_size <= hash_limit and p.is_file():
        h = hashlib.sha256()
        with p.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        sha = h.hexdigest()
    return Fingerprint(str(p), int(st.st_size), int(st.st_mtime_ns), sha)


def changed(fingerprints) -> list[Path]:
    """The files among ``fingerprints`` whose content differs on disk now (or appeared/vanished)."""
    out = []
    for fp in fingerprints:
        fp = fp if isinstance(fp, Fingerprint) else Fingerprint.from_dict(fp)
        if not fingerprint(fp.path).same_content(fp):
            out.append(Path(fp.path))
    return out
