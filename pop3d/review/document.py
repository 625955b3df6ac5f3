"""The user's edits of one sequence: clicks, verdicts and fixes, one undo history, autosaved.

:class:`EditDocument` holds the three stores, the shared
:class:`~pop3d.state.history.History` and the write-ahead journal. The app
pushes every edit through :attr:`EditDocument.edits` (a
:class:`~pop3d.review.journal.JournaledHistory`), so each one is on disk
before it is applied. Files in the workspace:

=======================================  ======================================
``Data/<T>.annotations.csv``             clicks (native format, read by ``pop3d template``)
``QA/verdicts.csv``                      verdicts (read by ``pop3d export``)
``QA/fixes.csv``                         manual corrections
``autosave/<T>.journal.jsonl``           snapshot of the saved state + every edit since
=======================================  ======================================

:meth:`EditDocument.open` reads the saved files, then, when a journal exists,
restores its snapshot and replays the edits made after it (a crash or kill -9
loses nothing that was journaled). :meth:`EditDocument.save` writes the three
files atomically and starts a new journal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..pipeline.annotations import NOT_VISIBLE, AnnotationStore, read_annotations, write_annotations
from ..state.history import History
from .fixes import FixStore, load_fixes, write_fixes
from .journal import Journal, JournaledHistory
from .verdicts import VerdictStore, load_verdicts, write_verdicts

__all__ = ["EditDocument"]


class EditDocument:
    """Clicks, verdicts and fixes of one sequence with undo and a write-ahead journal.

    Parameters
    ----------
    root : str or Path, the sequence's workspace folder
    trial : str, the sequence (trial) name used in file names
    cameras : sequence of str, (C,) camera names
    birds : sequence of str, (B,) bird IDs
    species : pop3d.species.Species
    history : History, optional, the shared undo history (a new one by default)

    Attributes
    ----------
    annotations : AnnotationStore
    verdicts : VerdictStore
    fixes : FixStore
    history : History
    edits : JournaledHistory, push / undo / redo / group through this
    recovered : int, journal steps replayed by :meth:`open`
    problems : list of str, journal records that could not be used
    """

    def __init__(self, root, trial: str, cameras, birds, species, history: History | None = None):
        self.root, self.trial, self.species = Path(root), str(trial), species
        kps = list(species.keypoint_names)
        self.annotations = AnnotationStore(list(cameras), list(birds), kps)
        parts = [b.prefix for b in species.bodies] + kps
        self.verdicts = VerdictStore(birds, parts)
        self.fixes = FixStore(birds, kps)
        self.history = history if history is not None else History()
        self.journal = Journal(self.root / "autosave" / f"{self.trial}.journal.jsonl")
        self.stores = {"annotations": self.annotations, "verdicts": self.verdicts, "fixes": self.fixes}
        self.edits = JournaledHistory(self.history, self.journal, self.stores, self.snapshot)
        self.recovered = 0
        self.problems: list[str] = []

    # ----- paths -----------------------------------------------------------------
    @property
    def annotations_path(self) -> Path:
        """``Data/<T>.annotations.csv``."""
        return self.root / "Data" / f"{self.trial}.annotations.csv"

    @property
    def verdicts_path(self) -> Path:
        """``QA/verdicts.csv``."""
        return self.root / "QA" / "verdicts.csv"

    @property
    def fixes_path(self) -> Path:
        """``QA/fixes.csv``."""
        return self.root / "QA" / "fixes.csv"

    # ----- open / save -------------------------------------------------------------
    @classmethod
    def open(cls, root, trial, cameras, birds, species, history=None) -> EditDocument:
        """Read the saved files and replay the journal (see the module docstring)."""
        doc = cls(root, trial, cameras, birds, species, history)
        records = doc.journal.records()
        doc.problems += doc.journal.problems
        if records and records[0].get("op") == "snapshot":
            doc.restore(records[0]["state"])
            records = records[1:]
        else:
            doc._load_files()
        doc.recovered = doc.edits.replay(records)
        if doc.recovered == 0:
            doc.history.set_clean()
        if not doc.journal.path.exists() or doc.problems:
            doc.journal.reset(doc.snapshot())  # a clean journal (no torn tail) from here on
        return doc

    def _load_files(self) -> None:
        if self.annotations_path.exists():
            read_annotations(self.annotations_path, self.annotations).redo()
        if self.verdicts_path.exists():
            load_verdicts(self.verdicts_path, self.verdicts)
        if self.fixes_path.exists():
            load_fixes(self.fixes_path, self.fixes)

    def save(self) -> list[Path]:
        """Write clicks, verdicts and fixes atomically, then start a new journal; marks the history clean."""
        out = [write_annotations(self.annotations_path, self.annotations),
               write_verdicts(self.verdicts_path, self.verdicts),
               write_fixes(self.fixes_path, self.fixes)]
        self.journal.reset(self.snapshot())
        self.history.set_clean()
        return out

    def close(self) -> None:
        """Close the journal file (the journal stays: unsaved edits are recovered on the next open)."""
        self.journal.close()

    # ----- snapshot ------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The whole state as a JSON-able dict."""
        a = self.annotations
        frames, xy, st = a.arrays()
        clicks = []
        for c, fi, b, k in zip(*st.nonzero()):
            v = NOT_VISIBLE if st[c, fi, b, k] == 2 else [float(x) for x in xy[c, fi, b, k]]
            clicks.append([int(c), int(frames[fi]), int(b), int(k), v])
        return {"annotations": clicks, "verdicts": [list(r) for r in self.verdicts.rows()],
                "fixes": [[f, b, k, [float(v) for v in X]] for f, b, k, X in self.fixes.rows()]}

    def restore(self, state: dict) -> None:
        """Fill the (empty) stores from a :meth:`snapshot` (no undo step)."""
        a = self.annotations
        for c, f, b, k, v in state.get("annotations", []):
            a._put(c, f, b, k, v if isinstance(v, str) else tuple(v))
        for f in {int(r[1]) for r in state.get("annotations", [])}:
            for c in range(len(a.cameras)):
                a.changed.emit(c, f)
        self.verdicts._rows = {self.verdicts.check(f, b, p): (v, n) for f, b, p, v, n in state.get("verdicts", [])}
        self.fixes._pts = {}
        for f, b, k, X in state.get("fixes", []):
            self.fixes._pts[self.fixes.check(f, b, k)] = np.asarray(X, np.float64)
