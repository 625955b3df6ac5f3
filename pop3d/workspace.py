"""Where pop3d writes for a sequence, and what it records about each output.

A workspace holds everything pop3d writes for one sequence: manual annotations,
templates, propagated CSVs, QA results, verdicts, proxies, autosave. By default it
is the sequence's ``POP3DAP_Data/`` folder (as in the reference pipeline); any other
folder can be given (datasets often sit on read-only shares). The published files
(``Annotation/``, ``CalibrationInfo/``, ``Videos/`` of the sequence) are never
written by pipeline steps: :meth:`Workspace.path` refuses them.

Every output gets a provenance record: pop3d version, parameters, inputs (path,
size, mtime and sha256 for files under 64 MiB).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import platform
from pathlib import Path

from ._version import __version__
from .atomic import write_text
from .errors import Pop3dError

__all__ = ["Workspace", "file_fingerprint"]

_PUBLISHED = ("Annotation", "CalibrationInfo", "Videos", "TrainingSplit")


def file_fingerprint(path, hash_limit: int = 64 << 20) -> dict:
    """Identify an input file: path, size, mtime, and sha256 when it is small enough."""
    p = Path(path)
    st = p.stat()
    rec = {"path": str(p.resolve()), "size": st.st_size, "mtime": st.st_mtime}
    if st.st_size <= hash_limit:
        h = hashlib.sha256()
        with p.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        rec["sha256"] = h.hexdigest()
    return rec


class Workspace:
    """The folder pop3d writes into for one sequence.

    Parameters
    ----------
    sequence_path : str or Path
        The sequence folder (``PigeonNN/SequenceS_nNN_DDMMYYYY``).
    root : str or Path, optional
        Another folder to write into (``--workspace``); default
        ``<sequence>/POP3DAP_Data``.
    """

    def __init__(self, sequence_path, root=None):
        self.sequence_path = Path(sequence_path)
        self.root = Path(root) if root is not None else self.sequence_path / "POP3DAP_Data"

    def __repr__(self) -> str:
        return f"Workspace({str(self.root)!r})"

    @property
    def trial(self) -> str:
        """The sequence (trial) name used in file names."""
        return self.sequence_path.name

    def path(self, *parts: str, mkdir: bool = True) -> Path:
        """A path inside the workspace; its folder is created unless ``mkdir=False``."""
        p = self.root.joinpath(*parts)
        self._guard(p)
        if mkdir:
            p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def _guard(self, p: Path) -> None:
        seq = self.sequence_path.resolve()
        rp = p.resolve()
        for name in _PUBLISHED:
            pub = seq / name
            if rp == pub or pub in rp.parents:
                raise Pop3dError(f"{p}: refusing to write into the published {name}/ folder; "
                                 "pop3d writes only into its workspace")

    # conventional sub-folders
    def annotation_dir(self) -> Path:
        """Propagated results in the published layout (``Annotation/``)."""
        return self.path("Annotation", "x").parent

    def data_dir(self) -> Path:
        """Pipeline inputs/side files (``Data/``: manual clicks, templates)."""
        return self.path("Data", "x").parent

    def qa_dir(self) -> Path:
        """QA results (``QA/``)."""
        return self.path("QA", "x").parent

    def provenance(self, step: str, params: dict | None = None, inputs=()) -> dict:
        """A provenance record for an output of ``step``."""
        return {
            "software": "pop3d",
            "version": __version__,
            "step": step,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "sequence": str(self.sequence_path),
            "parameters": params or {},
            "inputs": [file_fingerprint(p) for p in inputs if Path(p).exists()],
        }

    def write_provenance(self, relpath: str, step: str, params: dict | None = None,
                         inputs=()) -> Path:
        """Write ``<relpath>`` (JSON) with the provenance of ``step`` and return its path."""
        rec = self.provenance(step, params, inputs)
        return write_text(self.path(relpath), json.dumps(rec, indent=2, default=str) + "\n")
