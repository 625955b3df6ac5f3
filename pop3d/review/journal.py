"""Write-ahead journal of edits: a kill -9 loses at most the gesture in progress.

Every command is encoded as one JSON line, appended and fsynced **before** it
is applied; undo and redo are journaled the same way. The journal starts with
a snapshot of the saved state, so reopening = snapshot + replay of the records.
A torn last line (the process died while writing it) is ignored.

:class:`JournaledHistory` wraps the shared :class:`~pop3d.state.history.History`:
the app and tests push, undo and redo through it. The History has no hook that
announces a push before it is applied, nor a public view of its top command,
so the wrapper keeps the encoded undo/redo stacks itself; anything pushed on
the History directly (bypassing the wrapper) is caught by a length check and
answered with a fresh snapshot (:meth:`JournaledHistory.sync`).

Records::

    {"op": "snapshot", "state": {...}}          first line
    {"op": "push", "cmd": {...}}                a command, before it is applied
    {"op": "undo", "cmd": {...}} / "redo"       the command undone / redone
    {"op": "gbegin", "text": "..."}, {"op": "gpush", "cmd": {...}}, {"op": "gend"} / {"op": "gabort"}
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..errors import Pop3dError
from ..pipeline.annotations import SetPoint, SetPoints  # ClearPoints is a SetPoints
from ..state.history import Group
from .fixes import SetFix
from .verdicts import SetVerdict

__all__ = ["Journal", "JournaledHistory", "encode_command", "decode_command"]


class Journal:
    """An append-only JSON-lines file, fsynced after every record.

    Parameters
    ----------
    path : str or Path, e.g. ``<workspace>/autosave/<trial>.journal.jsonl``
    """

    def __init__(self, path):
        self.path = Path(path)
        self._fh = None
        self.problems: list[str] = []

    def append(self, record: dict) -> None:
        """Write one record and fsync it (the edit is durable when this returns)."""
        if self._fh is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "a", encoding="utf-8")
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def reset(self, state: dict) -> None:
        """Replace the journal by one snapshot record, atomically."""
        self.close()
        write_text(self.path, json.dumps({"op": "snapshot", "state": state}, separators=(",", ":")) + "\n")

    def records(self) -> list[dict]:
        """Every complete record; a torn or corrupt tail is dropped (and noted in :attr:`problems`)."""
        if not self.path.exists():
            return []
        out = []
        lines = self.path.read_text(encoding="utf-8").split("\n")
        for i, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except ValueError:
                last = all(not rest.strip() for rest in lines[i:])
                self.problems.append(f"{self.path}, line {i}: {'torn last record' if last else 'corrupt record'}"
                                     " ignored (with everything after it)")
                break
        return out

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
        return {"type": "SetPoint", "c": cmd.c, "f": cmd.frame, "b": cmd.b, "k": cmd.k,
                "new": _val(cmd.new), "old": _val(cmd.old)}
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
        cmd = SetPoint(stores["annotations"], rec["c"], rec["f"], rec["b"], rec["k"], _tup(rec["new"]))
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


# ----- the wrapper -------------------------------------------------------------------
class JournaledHistory:
    """Push, undo and redo on a History, journaling each step before applying it.

    Parameters
    ----------
    history : pop3d.state.history.History
    journal : Journal
    stores : dict, see :func:`decode_command`
    snapshot : callable () -> dict, the current state (for :meth:`sync`)
    """

    def __init__(self, history, journal: Journal, stores: dict, snapshot):
        self.history, self.journal, self.stores = history, journal, stores
        self._snapshot = snapshot
        self._undo: list[dict] = []
        self._redo: list[dict] = []
        self._group: list | None = None
        self.replaying = False

    def _log(self, record: dict) -> None:
        if not self.replaying:
            self.journal.append(record)

    def sync(self) -> None:
        """If the History was changed behind the journal's back, snapshot the current state."""
        if len(self.history) != len(self._undo) and self._group is None:
            self.journal.reset(self._snapshot())
            self._undo = [None] * len(self.history)  # not replayable, but counted
            self._redo = []

    def push(self, cmd) -> None:
        """Journal ``cmd`` then push it (apply)."""
        self.sync()
        enc = encode_command(cmd)
        if self._group is not None:
            self._log({"op": "gpush", "cmd": enc})
            self.history.push(cmd)
            self._group.append(enc)
            return
        self._log({"op": "push", "cmd": enc})
        self.history.push(cmd)
        self._undo.append(enc)
        self._redo.clear()

    @contextlib.contextmanager
    def group(self, text: str):
        """One undo step for every push in the block (journaled as a unit; rolled back on error)."""
        if self._group is not None:
            yield
            return
        self.sync()
        self._log({"op": "gbegin", "text": text})
        self._group = []
        try:
            with self.history.group(text):
                yield
        except BaseException:
            self._group = None
            self._log({"op": "gabort"})
            raise
        cmds, self._group = self._group, None
        self._log({"op": "gend"})
        if cmds:
            self._undo.append({"type": "Group", "text": text, "commands": cmds})
            self._redo.clear()

    def undo(self) -> bool:
        """Journal then undo one step; False when there is nothing to undo."""
        self.sync()
        if not self.history.can_undo:
            return False
        enc = self._undo.pop() if self._undo else None
        if enc is not None:
            self._log({"op": "undo", "cmd": enc})
        self.history.undo()
        self._redo.append(enc)
        if enc is None and not self.replaying:  # a step the journal cannot encode: snapshot after it
            self.journal.reset(self._snapshot())
        return True

    def redo(self) -> bool:
        """Journal then redo one step; False when there is nothing to redo."""
        self.sync()
        if not self.history.can_redo:
            return False
        enc = self._redo.pop() if self._redo else None
        if enc is not None:
            self._log({"op": "redo", "cmd": enc})
        self.history.redo()
        self._undo.append(enc)
        if enc is None and not self.replaying:
            self.journal.reset(self._snapshot())
        return True

    # ----- replay -----------------------------------------------------------------
    def replay(self, records: list[dict]) -> int:
        """Re-apply journal records after the snapshot; returns how many steps were replayed."""
        self.replaying = True
        n = 0
        try:
            pending: list | None = None
            text = ""
            for rec in records:
                op = rec.get("op")
                if op == "push":
                    self.push(decode_command(rec["cmd"], self.stores))
                elif op in ("undo", "redo"):
                    self._replay_undo_redo(op, rec["cmd"])
                elif op == "gbegin":
                    pending, text = [], rec.get("text", "")
                elif op == "gpush" and pending is not None:
                    pending.append(rec["cmd"])
                elif op == "gabort":
                    pending = None
                elif op == "gend" and pending is not None:
                    with self.group(text):
                        for enc in pending:
                            self.push(decode_command(enc, self.stores))
                    pending = None
                else:
                    continue
                n += 1
        finally:
            self.replaying = False
        return n

    def _replay_undo_redo(self, op: str, enc: dict) -> None:
        stack = self._undo if op == "undo" else self._redo
        if stack and stack[-1] == enc:
            (self.undo if op == "undo" else self.redo)()
        elif op == "undo":  # undoing a step from before the snapshot: apply its inverse
            decode_command(enc, self.stores).undo()
        else:
            self.push(decode_command(enc, self.stores))
