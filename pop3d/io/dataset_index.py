"""A dataset root at a glance: its metadata rows and sequence folders (nothing else read).

:func:`read_dataset` is the cheap entry point to a 3D-POP dataset root: it reads
``Pop3DMetadata.csv`` (or, without one, finds ``PigeonNN/Sequence*_n*_*`` folders)
and returns one :class:`DatasetEntry` per sequence; read a sequence itself with
:func:`pop3d.read_sequence`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..errors import Pop3dError
from ..names import check_name
from .layout import TRIAL_RE
from .metadata import METADATA_NAME, read_metadata, sequence_dir

__all__ = ["Dataset", "DatasetEntry", "read_dataset"]


@dataclass(frozen=True)
class DatasetEntry:
    """One sequence of a dataset root.

    Attributes
    ----------
    name : str, trial name ``SequenceS_nNN_DDMMYYYY``.
    path : Path, its folder (``<root>/PigeonNN/<name>``).
    exists : bool, the folder is there.
    metadata : dict, its metadata row (strings; ``Subjects`` a list), {} without metadata.
    """

    name: str
    path: Path
    exists: bool
    metadata: dict = field(default_factory=dict)

    @property
    def birds(self) -> list[str]:
        """Bird IDs of the metadata row (``Subjects`` order), [] without metadata."""
        return list(self.metadata.get("Subjects", []))


@dataclass(frozen=True)
class Dataset:
    """A dataset root: ``root``, ``metadata_file`` (None when absent), ``sequences``."""

    root: Path
    metadata_file: Path | None
    sequences: tuple[DatasetEntry, ...]

    @property
    def paths(self) -> list[Path]:
        """Folders of the sequences that exist, in metadata order."""
        return [s.path for s in self.sequences if s.exists]

    @property
    def missing(self) -> list[DatasetEntry]:
        """Sequences listed in the metadata whose folder is absent."""
        return [s for s in self.sequences if not s.exists]


def read_dataset(root: str | Path) -> Dataset:
    """Read a dataset root's metadata and locate its sequences.

    Parameters
    ----------
    root : str or Path, the folder holding ``Pop3DMetadata.csv`` and ``PigeonNN/``.

    Returns
    -------
    Dataset

    Raises
    ------
    Pop3dError
        ``root`` is not a folder, or has neither metadata nor sequence folders.
    FormatError
        A malformed metadata file or a trial name that cannot be a folder name.
    """
    root = Path(root)
    if not root.is_dir():
        raise Pop3dError(f"{root}: not a folder")
    meta = root / METADATA_NAME
    if meta.exists():
        entries = []
        for row in read_metadata(meta):
            check_name(row["TrialName"], "sequence", meta, line=row.get("_line"))
            p = sequence_dir(root, row)
            md = {k: v for k, v in row.items() if not k.startswith("_")}
            entries.append(DatasetEntry(row["TrialName"], p, p.is_dir(), md))
        return Dataset(root, meta, tuple(entries))
    found = sorted(p for p in root.glob("*/*") if p.is_dir() and TRIAL_RE.match(p.name))
    if not found:
        raise Pop3dError(f"{root}: no {METADATA_NAME} and no Sequence*_n*_* folders found")
    return Dataset(root, None, tuple(DatasetEntry(p.name, p, True) for p in found))
