"""Where pop3d writes for a sequence, and the one reader and writer of each result there.

A workspace holds everything pop3d writes for one sequence: manual annotations,
templates, propagated results, QA results, verdicts, fixes, proxies, autosave. By
default it is the sequence's ``POP3DAP_Data/`` folder (:data:`DEFAULT_NAME`, spelled
once as :data:`pop3d.io.layout.WORKSPACE_NAME`); any other folder can be given (datasets often sit on
read-only shares). The published files (``Annotation/``, ``CalibrationInfo/``,
``Videos/`` of the sequence) are never written by pipeline steps:
:meth:`Workspace.path` refuses them.

Every result has one reader and one writer here (the CLI, export, the Session and
the app call them; no other module opens these files), see the ownership map in
``docs/architecture.md``. Every read records the file's fingerprint
(:attr:`Workspace.reads`); every output records the fingerprints of its inputs, its
parameters and the pop3d version (:meth:`Workspace.provenance`);
:meth:`Workspace.changed_since` tells what changed on disk since.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
from pathlib import Path

from .._version import __version__
from ..atomic import write_text
from ..errors import Pop3dError
from ..fingerprint import Fingerprint, fingerprint
from ..io.layout import WORKSPACE_NAME, workspace_dir
from ..names import check_name, inside_root

__all__ = ["Workspace", "file_fingerprint", "DEFAULT_NAME", "default_root"]

#: The workspace folder inside a sequence, as in the reference pipeline (defined in pop3d.io.layout).
DEFAULT_NAME = WORKSPACE_NAME
_PUBLISHED = ("Annotation", "CalibrationInfo", "Videos", "TrainingSplit")


def default_root(sequence_path: str | Path) -> Path:
    """``<sequence>/POP3DAP_Data``."""
    return workspace_dir(sequence_path)


def file_fingerprint(path: str | Path) -> dict:
    """The JSON record of one input file (:func:`pop3d.fingerprint.fingerprint` as a dict)."""
    return fingerprint(path).to_dict()


class Workspace:
    """The folder pop3d writes into for one sequence, with a reader and a writer per result.

    Parameters
    ----------
    sequence_path : str or Path, optional
        The sequence folder (``PigeonNN/SequenceS_nNN_DDMMYYYY``).
    root : str or Path, optional
        Another folder to write into (``--workspace``); default
        ``<sequence>/POP3DAP_Data``. Needed when ``sequence_path`` is None.
    trial : str, optional
        The sequence name used in file names (default: the sequence folder's name).

    Attributes
    ----------
    reads : dict str -> Fingerprint
        Every file read through this workspace, as it was read.
    """

    def __init__(self, sequence_path: str | Path | None = None, root: str | Path | None = None,
                 trial: str | None = None) -> None:
        self.sequence_path = None if sequence_path is None else Path(sequence_path)
        if root is not None:
            self.root = Path(root)
        elif self.sequence_path is not None:
            self.root = default_root(self.sequence_path)
        else:
            raise Pop3dError("a workspace needs a sequence folder or a root folder")
        self._trial = None if trial is None else check_name(str(trial), "sequence")
        self.reads: dict[str, Fingerprint] = {}

    def __repr__(self) -> str:
        return f"Workspace({str(self.root)!r})"

    @property
    def trial(self) -> str:
        """The sequence (trial) name used in file names."""
        if self._trial is not None:
            return self._trial
        return self.sequence_path.name if self.sequence_path is not None else self.root.name

    def path(self, *parts: str, mkdir: bool = True) -> Path:
        """A path inside the workspace (never through a symbolic link out of it); its folder is
        created unless ``mkdir=False``."""
        p = inside_root(self.root, *parts)
        self._guard(p)
        if mkdir:
            p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def _guard(self, p: Path) -> None:
        if self.sequence_path is None:
            return
        seq = self.sequence_path.resolve()
        rp = p.resolve()
        for name in _PUBLISHED:
            pub = seq / name
            if rp == pub or pub in rp.parents:
                raise Pop3dError(f"{p}: refusing to write into the published {name}/ folder; "
                                 "pop3d writes only into its workspace")

    # ----- conventional sub-folders ---------------------------------------------------
    def annotation_dir(self) -> Path:
        """Propagated results in the published layout (``Annotation/``)."""
        return self.path("Annotation", "x").parent

    def data_dir(self) -> Path:
        """Pipeline inputs/side files (``Data/``: manual clicks, templates)."""
        return self.path("Data", "x").parent

    def qa_dir(self) -> Path:
        """QA results (``QA/``)."""
        return self.path("QA", "x").parent

    # ----- the workspace files (see the ownership map in docs/architecture.md) ----------
    @property
    def annotations_path(self) -> Path:
        """``Data/<T>.annotations.csv``: manual clicks (the app, ``annotate-sim``)."""
        return self.root / "Data" / f"{self.trial}.annotations.csv"

    @property
    def poses_path(self) -> Path:
        """``Data/<T>.poses.npz``: rigid-body poses per mo-cap frame."""
        return self.root / "Data" / f"{self.trial}.poses.npz"

    @property
    def propagation_path(self) -> Path:
        """``Annotation/<T>.propagation.npz``: pop3d's propagated arrays."""
        return self.root / "Annotation" / f"{self.trial}.propagation.npz"

    @property
    def flags_path(self) -> Path:
        """``QA/flags.csv``: QA flags."""
        return self.root / "QA" / "flags.csv"

    @property
    def verdicts_path(self) -> Path:
        """``QA/verdicts.csv``: the user's verdicts."""
        return self.root / "QA" / "verdicts.csv"

    @property
    def fixes_path(self) -> Path:
        """``QA/fixes.csv``: manual 3D corrections."""
        return self.root / "QA" / "fixes.csv"

    @property
    def qa_report_path(self) -> Path:
        """``QA/qa_report.json``."""
        return self.root / "QA" / "qa_report.json"

    @property
    def journal_path(self) -> Path:
        """``autosave/<T>.journal.jsonl``: the app's write-ahead journal."""
        return self.root / "autosave" / f"{self.trial}.journal.jsonl"

    def template_path(self, bird: str) -> Path:
        """``Data/<bird>.template.json``."""
        return self.root / "Data" / f"{check_name(bird, 'bird')}.template.json"

    # ----- fingerprints --------------------------------------------------------------
    def note_read(self, path: str | Path) -> Fingerprint:
        """Record that ``path`` was read (its fingerprint now) and return the fingerprint."""
        fp = fingerprint(path)
        self.reads[fp.path] = fp
        return fp

    def changed_since(self, fingerprints=None) -> list[Path]:
        """Files among ``fingerprints`` (default: everything read here) that differ on disk now.

        A file whose size and mtime are unchanged counts as unchanged without hashing it
        (cheap enough to poll every second); otherwise the content hash decides.
        """
        fps = self.reads.values() if fingerprints is None else fingerprints
        out = []
        for fp in fps:
            fp = fp if isinstance(fp, Fingerprint) else Fingerprint.from_dict(fp)
            try:
                st = os.stat(fp.path)
                if fp.exists and st.st_size == fp.size and st.st_mtime_ns == fp.mtime_ns:
                    continue
            except FileNotFoundError:
                if not fp.exists:
                    continue
            if not fingerprint(fp.path).same_content(fp):
                out.append(Path(fp.path))
        return out

    # ----- provenance ----------------------------------------------------------------
    def provenance(self, step: str, params: dict | None = None, inputs=None) -> dict:
        """A provenance record for an output of ``step``.

        ``inputs``: the files the output was made from (default: every file read through
        this workspace, :attr:`reads`); each is recorded with its fingerprint.
        """
        if inputs is None:
            fps = list(self.reads.values())
        else:
            fps = [f if isinstance(f, Fingerprint) else fingerprint(f) for f in inputs]
        return {
            "software": "pop3d",
            "version": __version__,
            "step": step,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "sequence": str(self.sequence_path) if self.sequence_path is not None else None,
            "parameters": params or {},
            "inputs": [fp.to_dict() for fp in fps if fp.exists],
        }

    def write_provenance(self, relpath: str, step: str, params: dict | None = None,
                         inputs=None) -> Path:
        """Write ``<relpath>`` (JSON) with the provenance of ``step`` and return its path."""
        rec = self.provenance(step, params, inputs)
        return write_text(self.path(relpath), json.dumps(rec, indent=2, default=str) + "\n")

    # ----- readers and writers (one per result; implemented in the sub-modules) ---------
    from .results import (read_annotations, read_checked_propagation, read_fixes, read_flags, read_pose_fits, read_poses,  # noqa: E402
                          read_propagation, read_propagation_arrays, read_qa_report, read_verdicts,
                          rejected_mask, write_annotations, write_fixes, write_flags, write_poses,
                          write_propagation, write_qa_report, write_verdicts, read_reference_annotations,
                          write_reference_annotations)
    from .templates import (custom_features_path, read_template, read_template_doc,  # noqa: E402
                            read_template_status, read_timing, template_status_path, timing_path,
                            write_custom_features, write_templates)
