"""Write-ahead journal of edits: a kill -9 loses at most the gesture in progress.

Every step of the one undo :class:`~pop3d.state.history.History` is encoded as
one JSON line, appended and fsynced **before** the History applies it: the
journal observes the History through its hook (:meth:`History.observe`), so
there is one push API (``history.push`` / ``undo`` / ``redo`` / ``group``) and
no second undo stack. The journal starts with a snapshot of the state and the
fingerprints of the files that state was based on, so reopening = snapshot +
replay of the records, when those files are unchanged (see
:meth:`pop3d.review.document.EditDocument.open`).

A torn last line (the process died while writing it) is ignored. A corrupt or
non-UTF-8 record in the middle is skipped (the records after it are kept), a
dated copy of the damaged file is kept beside it, and :attr:`Journal.problems`
says so; the journal is then rewritten from the recovered state, never dropping
later records.

Records::

    {"op": "snapshot", "state": {...}, "based_on": {name: fingerprint}, "saved": bool}   first line
    {"op": "push", "cmd": {...}}                a command, before it is applied
    {"op": "undo", "cmd": {...}} / "redo"       the command undone / redone
    {"op": "gbegin", "text": "..."}, {"op": "gpush", "cmd": {...}}, {"op": "gend"} / {"op": "gabort"}
    {"op": "seal"}                              end of a gesture (drags merge up to it)
    {"op": "saved", "files": {name: fingerprint}}   a file was saved (its new fingerprint)
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..errors import Pop3dError
from ..annotation.store import SetPoint, SetPoints  # ClearPoints is a SetPoints
from ..state.history import Group
from .fixes import SetFix
from .verdicts import SetVerdict

__all__ = ["Journal", "HistoryJournal", "encode_command", "decode_command", "dated_name"]


def dated_name(path: Path, what: str) -> Path:
    """``<stem>.<what>-<UTC date-time>.jsonl`` beside ``path`` (unique)."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    base = path.name.removesuffix(".jsonl")
    out = path.with_name(f"{base}.{what}-{stamp}.jsonl")
    n = 1
    while out.exists():
        n += 1
        out = path.with_name(f"{base}.{what}-{stamp}-{n}.jsonl")
    return out


class Journal:
    """An append-only JSON-lines file, fsynced after every record.

    Parameters
    ----------
    path : str or Path, e.g. ``<workspace>/autosave/<trial>.journal.jsonl``

    Attributes
    ----------
    problems : list of str, records that could not be used (one line each)
    damaged_copy : Path or None, the copy kept of a damaged journal
    """

    def __init__(self, path):
        self.path = Path(path)
        self._fh = None
        self.problems: list[str] = []
        self.damaged_copy: Path | None = None

    def append(self, record: dict) -> None:
        """Write one record and fsync it (the edit is durable when this returns)."""
        if self._fh is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "a", encoding="utf-8")
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def reset(self, state: dict, based_on: dict | None = None, saved: bool = False) -> None:
        """Replace the journal by one snapshot record, atomically.

        ``based_on``: {name: fingerprint dict} of the files the state was read from or
        saved to; ``saved``: the state equals those files (nothing unsaved).
        """
        self.close()
        rec = {"op": "snapshot", "state": state, "based_on": based_on or {}, "saved": bool(saved)}
        write_text(self.path, json.dumps(rec, separators=(",", ":")) + "\n")

    def records(self) -> list[dict]:
        """Every usable record; damaged ones are skipped and noted (see the module docstring)."""
        if not self.path.exists():
            return []
        lines = self.path.read_bytes().split(b"\n")
        last = max((i for i, ln in enumerate(lines) if ln.strip()), default=-1)
        out, damaged = [], False
        for i, raw in enumerate(lines):
            if not raw.strip():
                continue
            try:
                rec = json.loads(raw.decode("utf-8"))
                if not isinstance(rec, dict):
                    raise ValueError("not a record")
                out.append(rec)
            except ValueError as exc:  # UnicodeDecodeError is a ValueError
                kind = "not UTF-8" if isinstance(exc, UnicodeDecodeError) else "corrupt"
                if i == last and kind == "corrupt":
                    self.problems.append(f"{self.path}, line {i + 1}: torn last record ignored")
                    continue
                damaged = True
                self.problems.append(f"{self.path}, line {i + 1}: {kind} record skipped "
                                     "(the records after it are kept)")
        if damaged:
            self.damaged_copy = dated_name(self.path, "damaged")
            shutil.copy2(self.path, self.damaged_copy)
            self.problems.append(f"{self.path}: a copy of the damaged journal is kept as {self.damaged_copy}")
        return out

    def set_aside(self) -> Path:
        """Move the journal to a dated copy beside it (``<T>.journal.set-aside-<date>.jsonl``)."""
        self.close()
        dest = dated_name(self.path, "set-aside")
        os.replace(self.path, dest)
        return dest

    def close(self) -> None:
        """Close the file handle (appending reopens it)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None


# ----- codec ---------------------------------------------------------------------
def _val(v):
    return v if v is None or isinstance(v, str) else [float(x) for x in v]


def _pt(v):
    return None if v is None else [float(x) for x in v]


def encode_command(cmd) -> dict:
    """A JSON-able dict for a command of the annotation, verdict or fix stores (or a Group of them)."""
    if isinstance(cmd, SetPoint):
        rec = {"type": "SetPoint", "c": cmd.c, "f": cmd.frame, "b": cmd.b, "k": cmd.k,
               "new": _val(cmd.new), "old": _val(cmd.old)}
        drag = None if cmd.merge_key is None else cmd.merge_key[1]
        if isinstance(drag, (int, str)):
            rec["drag"] = drag  # replayed drags merge as they did
        return rec
    if isinstance(cmd, SetPoints):  # ClearPoints too
        return {"type": "SetPoints", "text": cmd.text,
                "items": [[c, f, b, k, _val(v), _val(o)] for c, f, b, k, v, o in cmd.items]}
    if isinstance(cmd, SetVerdict):
        return {"type": "SetVerdict", "key": list(cmd.key), "new": None if cmd.new is None else list(cmd.new),
                "old": None if cmd.old is None else list(cmd.old)}
    if isinstance(cmd, SetFix):
        return {"type": "SetFix", "key": list(cmd.key), "new": _pt(cmd.new), "old": _pt(cmd.old)}
    if isinstance(cmd, Group):
        return {"type": "Group", "text": cmd.text, "commands": [encode_command(c) for c in cmd.commands]}
    raise Pop3dError(f"cannot journal a {type(cmd).__name__} command (no encoder)")


def _tup(v):
    return v if v is None or isinstance(v, str) else tuple(v)


def decode_command(rec: dict, stores: dict):
    """Rebuild a command from :func:`encode_command` output.

    ``stores``: {"annotations": AnnotationStore, "verdicts": VerdictStore, "fixes": FixStore}.
    The command keeps the recorded old values (it does not re-read them).
    """
    kind = rec.get("type")
    if kind == "SetPoint":
        cmd = SetPoint(stores["annotations"], rec["c"], rec["f"], rec["b"], rec["k"], _tup(rec["new"]),
                       drag=rec.get("drag"))
        cmd.old = _tup(rec["old"])
    elif kind == "SetPoints":
        cmd = SetPoints(stores["annotations"], [], text=rec["text"])
        cmd.items = [(c, f, b, k, _tup(v), _tup(o)) for c, f, b, k, v, o in rec["items"]]
    elif kind == "SetVerdict":
        f, bird, part = rec["key"]
        new = rec["new"]
        cmd = SetVerdict(stores["verdicts"], f, bird, part, None if new is None else new[0],
                         "" if new is None else new[1])
        cmd.old = None if rec["old"] is None else tuple(rec["old"])
    elif kind == "SetFix":
        f, bird, kp = rec["key"]
        cmd = SetFix(stores["fixes"], f, bird, kp, rec["new"])
        cmd.old = None if rec["old"] is None else np.asarray(rec["old"], np.float64)
    elif kind == "Group":
        cmd = Group(rec["text"], [decode_command(c, stores) for c in rec["commands"]])
    else:
        raise Pop3dError(f"journal: unknown command type {kind!r}")
    return cmd


# ----- the observer -----------------------------------------------------------------
class HistoryJournal:
    """Journals every step of a History before the History applies it (an observer of its hook).

    Parameters
    ----------
    history : pop3d.state.history.History
    journal : Journal
    stores : dict, see :func:`decode_command`
    snapshot : callable () -> None
        Rewrites the journal as a snapshot of the current state; called after a step
        whose command cannot be encoded (a command of another kind pushed on the History).
    """

    def __init__(self, history, journal: Journal, stores: dict, snapshot):
        self.history, self.journal, self.stores = history, journal, stores
        self._snapshot = snapshot
        self._opaque = False
        self.replaying = False
        history.observe(self)

    def detach(self) -> None:
        """Stop journaling this History."""
        self.history.unobserve(self)

    def _log(self, record: dict) -> None:
        if not self.replaying:
            self.journal.append(record)

    def _encode(self, cmd):
        try:
            return encode_command(cmd)
        except Pop3dError:
            self._opaque = True
            return None

    def __call__(self, stage: str, event: str, payload=None) -> None:
        if self.replaying:
            return
        if stage == "after":
            if self._opaque and not self.history.in_group:
                self._opaque = False
                self._snapshot()
            return
        if event in ("push", "undo", "redo"):
            enc = self._encode(payload)
            if enc is not None:
                op = "gpush" if event == "push" and self.history.in_group else event
                self._log({"op": op, "cmd": enc})
        elif event == "group_begin":
            self._log({"op": "gbegin", "text": payload})
        elif event == "group_end":
            self._log({"op": "gend"})
        elif event == "group_abort":
            self._log({"op": "gabort"})
        elif event == "seal":
            self._log({"op": "seal"})

    # ----- replay -----------------------------------------------------------------
    def replay(self, records: list[dict]) -> int:
        """Re-apply journal records after the snapshot on the History; returns the steps replayed."""
        h = self.history
        self.replaying = True
        n = 0
        try:
            pending: list | None = None
            text = ""
            for rec in records:
                op = rec.get("op")
                try:
                    if op == "push":
                        h.push(decode_command(rec["cmd"], self.stores))
                    elif op in ("undo", "redo"):
                        self._replay_undo_redo(op, rec["cmd"])
                    elif op == "gbegin":
                        pending, text = [], rec.get("text", "")
                    elif op == "gpush" and pending is not None:
                        pending.append(rec["cmd"])
                    elif op == "gabort":
                        pending = None
                    elif op == "gend" and pending is not None:
                        with h.group(text):
                            for enc in pending:
                                h.push(decode_command(enc, self.stores))
                        pending = None
                    elif op == "seal":
                        h.seal()
                        continue
                    else:
                        continue
                except (Pop3dError, KeyError, TypeError, ValueError) as exc:
                    self.journal.problems.append(f"{self.journal.path}: a {op} record could not be replayed "
                                                 f"({exc}); skipped")
                    continue
                n += 1
        finally:
            self.replaying = False
        return n

    def _replay_undo_redo(self, op: str, enc: dict) -> None:
        h = self.history
        nxt = h.top if op == "undo" else (h._redo[-1] if h.can_redo else None)
        if nxt is not None and self._same(nxt, enc):
            (h.undo if op == "undo" else h.redo)()
        elif op == "undo":  # undoing a step from before the snapshot: apply its inverse
            decode_command(enc, self.stores).undo()
        else:
            h.push(decode_command(enc, self.stores))

    @staticmethod
    def _same(cmd, enc: dict) -> bool:
        try:
            return encode_command(cmd) == enc
        except Pop3dError:
            return False
