"""The user's edits of one sequence: clicks, verdicts and fixes, one undo history, autosaved.

:class:`EditDocument` holds the three stores, the one
:class:`~pop3d.state.history.History` and the write-ahead journal (an observer of
that History, :class:`~pop3d.review.journal.HistoryJournal`): every edit pushed on
the History is on disk before it is applied. Files (read and written only through
:class:`pop3d.workspace.Workspace`):

=======================================  ======================================
``Data/<T>.annotations.csv``             clicks (native format, read by ``pop3d template``)
``QA/verdicts.csv``                      verdicts (read by ``pop3d export``)
``QA/fixes.csv``                         manual corrections
``autosave/<T>.journal.jsonl``           snapshot + fingerprints of the files + every edit since
=======================================  ======================================

**Open.** The files are always read (their fingerprints recorded). The journal is
restored (snapshot + replay) only when the files are still those its snapshot was
based on. When they changed (``pop3d annotate-sim``, another process, a copy) or
the journal has no fingerprints (written before they were recorded), the journal
is *stale*: an interactive open asks ``on_stale`` (the app: restore over, merge, or
set aside); a non-interactive open never restores over newer files: it sets the
journal aside as a dated copy and says so in :attr:`EditDocument.notice`.

**Save** is compare-and-swap under the workspace lock: a file still as loaded is
written; a file changed on disk since is merged row by row (rows changed on one
side only take that side; rows changed on both raise
:class:`~pop3d.errors.ConflictError` listing them, and nothing is written). The
files of one save are committed together (:func:`pop3d.atomic.commit_set`).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from ..atomic import commit_set
from ..errors import ConflictError
from ..fingerprint import Fingerprint, fingerprint
from ..lock import workspace_lock
from ..annotation.store import NOT_VISIBLE, AnnotationStore, write_annotations
from ..state.history import History
from ..workspace import Workspace
from ..workspace.merge import merge_rows
from .fixes import FixStore, fixes_text
from .journal import HistoryJournal, Journal
from .verdicts import VerdictStore, verdicts_text

__all__ = ["EditDocument", "FILES", "STALE_CHOICES"]

#: the three files of a document, in save order
FILES = ("annotations", "verdicts", "fixes")
#: what an interactive open may answer about a stale journal
STALE_CHOICES = ("restore", "merge", "aside")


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
    n_frames : int, optional, F: frames outside ``0 .. F-1`` in the files are refused

    Attributes
    ----------
    annotations : AnnotationStore
    verdicts : VerdictStore
    fixes : FixStore
    history : History, the one undo history: push / undo / redo / group on it
    edits : History, the same object (kept for callers written against the old wrapper)
    workspace : Workspace, the one reader/writer of the files
    recovered : int, journal steps replayed by :meth:`open`
    problems : list of str, journal records that could not be used
    notice : str, one line about a stale journal ("" when none)
    stale : list of str, names of the files that changed since the journal (empty when none)
    """
    def __init__(self, root, trial: str, cameras, birds, species, history: History | None = None,
                 n_frames: int | None = None):
        self.root, self.trial, self.species = Path(root), str(trial), species
        self.workspace = Workspace(root=self.root, trial=self.trial)
        self.n_frames = n_frames
        kps = list(species.keypoint_names)
        self.annotations = AnnotationStore(list(cameras), list(birds), kps)
        parts = [b.prefix for b in species.bodies] + kps
        self.verdicts = VerdictStore(birds, parts)
        self.fixes = FixStore(birds, kps)
        self.history = history if history is not None else History()
        self.edits = self.history
        self.journal = Journal(self.workspace.journal_path)
        self.stores = {"annotations": self.annotations, "verdicts": self.verdicts, "fixes": self.fixes}
        self.observer = HistoryJournal(self.history, self.journal, self.stores, self._snapshot_journal)
        self.recovered = 0
        self.problems: list[str] = []
        self.notice = ""
        self.stale: list[str] = []
        self.base_fps: dict[str, Fingerprint] = {}
        self.base_rows: dict[str, dict] = {n: {} for n in FILES}
        self._saving = False

    # ----- paths -----------------------------------------------------------------
    @property
    def annotations_path(self) -> Path:
        """``Data/<T>.annotations.csv``."""
        return self.workspace.annotations_path

    @property
    def verdicts_path(self) -> Path:
        """``QA/verdicts.csv``."""
        return self.workspace.verdicts_path

    @property
    def fixes_path(self) -> Path:
        """``QA/fixes.csv``."""
        return self.workspace.fixes_path

    def path_of(self, name: str) -> Path:
        """The file of ``name`` (one of :data:`FILES`)."""
        return self._path(name)

    def _path(self, name: str) -> Path:
        return {"annotations": self.annotations_path, "verdicts": self.verdicts_path,
                "fixes": self.fixes_path}[name]

    # ----- open ------------------------------------------------------------------------
    @classmethod
    def open(cls, root: str | Path, trial, cameras, birds, species, history=None, on_stale=None,
             n_frames: int | None = None) -> EditDocument:
        """Read the files, then restore the journal when it is based on them (see the module docstring).

        Parameters
        ----------
        on_stale : callable (doc, changed_names) -> "restore" | "merge" | "aside", optional
            Asked when the journal is stale and holds something the files lack (the app's
            dialog). "restore": the journal's state over the files; "merge": the files plus
            the journal's edits replayed on top; "aside" (the default without ``on_stale``):
            the files, the journal kept as a dated copy.
        """
        doc = cls(root, trial, cameras, birds, species, history, n_frames)
        doc._load_files()
        records = doc.journal.records()
        doc.problems += doc.journal.problems
        if not records or records[0].get("op") != "snapshot":
            if records:
                doc.problems.append(f"{doc.journal.path}: no snapshot record; journal set aside as "
                                    f"{doc.journal.set_aside()}")
            doc._reset_journal(saved=True)
            doc.history.set_clean()
            return doc
        first, rest = records[0], records[1:]
        based = dict(first.get("based_on") or {})
        for rec in rest:
            if rec.get("op") == "saved":
                based.update(rec.get("files") or {})
        doc.stale = doc._changed_since(based)
        edits = [r for r in rest if r.get("op") not in ("saved", "seal")]
        if not doc.stale:
            doc._restore_and_replay(first["state"], rest)
        elif not edits and (first.get("saved") or first.get("state") == doc.snapshot()):
            doc.journal.problems.clear()  # nothing unsaved in it: the files are the state
        else:
            choice = on_stale(doc, list(doc.stale)) if on_stale is not None else "aside"
            doc._resolve_stale(choice, first["state"], rest)
        if doc.recovered == 0:
            doc.history.set_clean()
        if doc.stale or doc.problems or not doc.journal.path.exists():
            doc._reset_journal(saved=doc.rows() == doc.base_rows)  # a clean journal from here on
        return doc

    def _changed_since(self, based: dict) -> list[str]:
        if not all(n in based for n in FILES):
            return list(FILES)  # a journal without fingerprints counts as stale
        return [n for n in FILES if not Fingerprint.from_dict(based[n]).same_content(self.base_fps[n])]

    def _restore_and_replay(self, state: dict, records: list) -> None:
        self._clear_stores()
        self.restore(state)
        self.recovered = self.observer.replay(records)
        self.problems += [p for p in self.journal.problems if p not in self.problems]

    def _resolve_stale(self, choice: str, state: dict, records: list) -> None:
        changed = ", ".join(self._path(n).name for n in self.stale)
        if choice == "restore":
            self._restore_and_replay(state, records)
            self.notice = f"{self.journal.path}: restored the autosave over newer {changed}"
        elif choice == "merge":
            self.recovered = self.observer.replay(records)
            self.notice = f"{self.journal.path}: replayed {self.recovered} unsaved edits over newer {changed}"
        else:
            aside = self.journal.set_aside()
            self.notice = (f"{self.journal.path}: the autosave is older than {changed}; showing the files, "
                           f"autosave set aside as {aside}")

    def _load_files(self) -> None:
        ws = self.workspace
        ws.read_annotations(self.annotations)
        ws.read_verdicts(self.verdicts, self.n_frames)
        ws.read_fixes(self.fixes, self.n_frames)
        for name in FILES:
            self.base_fps[name] = ws.reads[os.path.abspath(self._path(name))]
        self.base_rows = self.rows()

    def _clear_stores(self) -> None:
        self.annotations._xy.clear()
        self.annotations._st.clear()
        self.verdicts._rows.clear()
        self.fixes._pts.clear()

    # ----- journal ---------------------------------------------------------------------
    def _based_on(self) -> dict:
        return {n: fp.to_dict() for n, fp in self.base_fps.items()}

    def _reset_journal(self, saved: bool) -> None:
        self.journal.reset(self.snapshot(), self._based_on(), saved=saved)

    def _snapshot_journal(self) -> None:
        self._reset_journal(saved=False)

    # ----- save ------------------------------------------------------------------------
    def save(self, names=FILES) -> list[Path]:
        """Compare-and-swap save of ``names`` (default all three files; see the module docstring).

        Returns the paths written. Raises :class:`~pop3d.errors.ConflictError` (nothing
        written) when another process changed the same rows. Saving all three files
        marks the history clean and starts a new journal.
        """
        if self._saving:
            return []
        names = tuple(names)
        self._saving = True
        try:
            with workspace_lock(self.root):
                pulled = self._merge_from_disk(names)
                with commit_set(self.root) as files:
                    for name in names:
                        files.write_text(self._path(name), self._text(name))
                mine = self.rows()
                for name in names:
                    self.base_fps[name] = fingerprint(self._path(name))
                    self.base_rows[name] = mine[name]
        finally:
            self._saving = False
        if set(names) == set(FILES):
            self._reset_journal(saved=True)
            self.history.set_clean()
        elif pulled:
            self._reset_journal(saved=False)
        else:
            self.journal.append({"op": "saved", "files": {n: self.base_fps[n].to_dict() for n in names}})
        return [self._path(n) for n in names]

    def reload_changed(self) -> list[str]:
        """Take in what another process changed in the three files since they were loaded or saved.

        Rows changed on disk only are laid into the stores (no undo step; the views update
        through the stores' signals); unsaved edits stay. Rows changed on both sides stay as
        edited here (the next save reports them). Cheap when nothing changed (a ``stat``
        per file): the app calls it every second. Returns the names of the files taken in.
        """
        if self._saving:
            return []
        changed = [n for n in FILES if self.workspace.changed_since([self.base_fps[n]])]
        if not changed:
            return []
        self._saving = True  # no save from the stores' signals while the rows come in
        try:
            fps = {n: fingerprint(self._path(n)) for n in changed}
            try:
                self._merge_from_disk(changed)
            except ConflictError:
                return []
            self.base_fps.update(fps)
        finally:
            self._saving = False
        self._reset_journal(saved=self.rows() == self.base_rows)
        return changed

    def _merge_from_disk(self, names) -> bool:
        """Merge rows changed on disk since load into the stores; True when any came in."""
        plans, conflicts = {}, []
        mine = self.rows()
        for name in names:
            if fingerprint(self._path(name)).same_content(self.base_fps.get(name, fingerprint(self._path(name)))):
                continue
            theirs = self._read_disk_rows(name)
            merged, conf = merge_rows(self.base_rows[name], mine[name], theirs)
            conflicts += [(self._path(name).name, *k) for k in conf]
            plans[name] = (merged, theirs)
        if conflicts:
            shown = "; ".join(" ".join(map(str, c)) for c in conflicts[:5])
            more = f" and {len(conflicts) - 5} more" if len(conflicts) > 5 else ""
            raise ConflictError(f"{self.root}: another process changed the same rows since they were loaded "
                                f"({shown}{more}); nothing saved", conflicts)
        pulled = False
        for name, (merged, theirs) in plans.items():
            pulled |= merged != mine[name]
            self._set_rows(name, merged)
            self.base_rows[name] = theirs
        return pulled

    def _read_disk_rows(self, name: str) -> dict:
        other = EditDocument(self.root, self.trial, self.annotations.cameras, self.verdicts.birds, self.species,
                             n_frames=self.n_frames)
        other.observer.detach()
        ws = other.workspace
        {"annotations": lambda: ws.read_annotations(other.annotations),
         "verdicts": lambda: ws.read_verdicts(other.verdicts, self.n_frames),
         "fixes": lambda: ws.read_fixes(other.fixes, self.n_frames)}[name]()
        return other.rows()[name]

    def _text(self, name: str) -> str:
        if name == "verdicts":
            return verdicts_text(self.verdicts)
        if name == "fixes":
            return fixes_text(self.fixes)
        return _annotations_text(self.annotations)

    # ----- rows (the merge unit of each file) -----------------------------------------
    def rows(self) -> dict[str, dict]:
        """{file name: {key: value}} of the three stores (keys as in :meth:`snapshot`)."""
        s = self.snapshot()
        return {"annotations": {tuple(r[:4]): (r[4] if isinstance(r[4], str) else tuple(r[4]))
                                for r in s["annotations"]},
                "verdicts": {tuple(r[:3]): tuple(r[3:]) for r in s["verdicts"]},
                "fixes": {tuple(r[:3]): tuple(r[3]) for r in s["fixes"]}}

    def _set_rows(self, name: str, rows: dict) -> None:
        """Make one store hold exactly ``rows`` (no undo step: this is what is on disk); emits changes."""
        cur = self.rows()[name]
        keys = [k for k in set(cur) | set(rows) if cur.get(k) != rows.get(k)]
        if name == "annotations":
            for c, f, b, k in keys:
                self.annotations._put(c, f, b, k, rows.get((c, f, b, k)))
            for c, f in {(k[0], k[1]) for k in keys}:
                self.annotations.changed.emit(c, f)
        elif name == "verdicts":
            for k in keys:
                self.verdicts._put(k, rows.get(k))
        else:
            for k in keys:
                v = rows.get(k)
                self.fixes._put(k, None if v is None else np.asarray(v, np.float64))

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


def _annotations_text(store: AnnotationStore) -> str:
    """The native annotation CSV text (the format of :func:`pop3d.annotation.store.write_annotations`)."""
    with tempfile.TemporaryDirectory(prefix="pop3d-ann-") as tmp:
        p = write_annotations(Path(tmp) / "a.csv", store)
        return p.read_text(encoding="utf-8")
