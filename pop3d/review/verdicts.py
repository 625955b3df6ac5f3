"""The user's verdicts on flagged frames: ``QA/verdicts.csv`` in the workspace.

One row per (video frame, bird, body part): ``frame,bird,body_part,verdict,note``.

* ``verdict`` is ``accept`` (the propagated keypoints are right), ``reject``
  (they are wrong: export leaves them out, see :mod:`pop3d.export.loading`) or
  ``fix`` (wrong, and corrected by hand: the corrections live in
  ``QA/fixes.csv``, :mod:`pop3d.review.fixes`).
* ``body_part`` is a rigid-body prefix (``hd``, ``bp``), a keypoint name
  (``hd_beak``) or empty for the whole bird.
* ``note`` is free text (optional column): any characters, including line breaks,
  form feeds, ``\u2028`` and quotes, round-trip (written and read with the ``csv``
  module, never split into lines first).

Every change goes through :class:`SetVerdict` on the shared undo
:class:`~pop3d.state.history.History`; :attr:`VerdictStore.changed` fires on
each change. Files are written atomically (:func:`pop3d.atomic.write_text`).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
from psygnal import Signal

from ..atomic import write_text
from ..errors import FormatError, Pop3dError

__all__ = ["VERDICTS", "VerdictStore", "SetVerdict", "read_verdicts", "write_verdicts", "load_verdicts",
           "normalise_verdict", "verdicts_text"]

#: the verdicts a user can give
VERDICTS = ("accept", "reject", "fix")
_ALIASES = {"ok": "accept", "accepted": "accept", "good": "accept", "rejected": "reject", "bad": "reject",
            "wrong": "reject", "fail": "reject", "failed": "reject", "fixed": "fix"}
_FIELDS = ["frame", "bird", "body_part", "verdict", "note"]


def normalise_verdict(text: str) -> str:
    """``accept``/``reject``/``fix`` from a verdict or a common synonym (Pop3dError otherwise)."""
    v = str(text).strip().lower()
    v = _ALIASES.get(v, v)
    if v not in VERDICTS:
        raise Pop3dError(f"verdict must be one of {', '.join(VERDICTS)}, got {text!r}")
    return v


class VerdictStore:
    """Verdicts of one sequence, keyed by (frame, bird, body_part).

    Parameters
    ----------
    birds : sequence of str, (B,) bird IDs
    body_parts : sequence of str
        Allowed ``body_part`` values besides ``""``: body prefixes and keypoint names
        (empty: anything).
    """
    changed = Signal(int, str)  # video frame, bird

    def __init__(self, birds, body_parts=()):
        self.birds = list(birds)
        self.body_parts = set(body_parts)
        self._rows: dict[tuple[int, str, str], tuple[str, str]] = {}

    def check(self, frame, bird, body_part="") -> tuple[int, str, str]:
        """Normalised key; Pop3dError for an unknown bird or body part or a negative frame."""
        frame = int(frame)
        if frame < 0:
            raise Pop3dError(f"video frame {frame} is negative")
        bird = str(bird)
        if bird not in self.birds:
            raise Pop3dError(f"unknown bird {bird!r}; known: {', '.join(self.birds)}")
        part = "" if body_part in (None, "all", "bird") else str(body_part).strip()
        if part and self.body_parts and part not in self.body_parts:
            raise Pop3dError(f"unknown body part {part!r}; known: {', '.join(sorted(self.body_parts))}")
        return frame, bird, part

    def get(self, frame, bird, body_part="") -> tuple[str, str] | None:
        """(verdict, note) or None."""
        return self._rows.get(self.check(frame, bird, body_part))

    def rows(self) -> list[tuple[int, str, str, str, str]]:
        """(frame, bird, body_part, verdict, note), sorted by frame, bird order, body part."""
        order = {b: i for i, b in enumerate(self.birds)}
        keys = sorted(self._rows, key=lambda k: (k[0], order[k[1]], k[2]))
        return [(*k, *self._rows[k]) for k in keys]

    def __len__(self) -> int:
        return len(self._rows)

    def frame_mask(self, n_frames: int) -> np.ndarray:
        """(F, B) bool: frames with at least one verdict per bird (for the timeline)."""
        out = np.zeros((int(n_frames), len(self.birds)), bool)
        for f, bird, _ in self._rows:
            if f < n_frames:
                out[f, self.birds.index(bird)] = True
        return out

    def _put(self, key, value) -> None:
        if value is None:
            self._rows.pop(key, None)
        else:
            self._rows[key] = value
        self.changed.emit(key[0], key[1])


class SetVerdict:
    """Give (or clear, ``verdict=None``) the verdict of one (frame, bird, body part); undoable."""

    merge_key = None

    def __init__(self, store: VerdictStore, frame, bird, body_part="", verdict=None, note: str = ""):
        self.store = store
        self.key = store.check(frame, bird, body_part)
        self.new = None if verdict is None else (normalise_verdict(verdict), str(note or ""))
        self.old = store._rows.get(self.key)
        what = "clear verdict" if self.new is None else self.new[0]
        self.text = f"{what} frame {self.key[0]} {self.key[1]} {self.key[2] or 'all'}"

    def redo(self) -> None:
        """Apply the new verdict."""
        self.store._put(self.key, self.new)

    def undo(self) -> None:
        """Restore the previous verdict."""
        self.store._put(self.key, self.old)


def verdicts_text(store: VerdictStore) -> str:
    """The CSV text of every verdict (quoted as the ``csv`` module does)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    quoted = csv.writer(buf, lineterminator="\n", quoting=csv.QUOTE_ALL)  # a bare \r is not quoted otherwise
    w.writerow(_FIELDS)
    for row in store.rows():
        (quoted if "\r" in row[4] else w).writerow(row)
    return buf.getvalue()


def write_verdicts(path: str | Path, store: VerdictStore) -> Path:
    """Write every verdict to ``path`` (``QA/verdicts.csv``), atomically."""
    return write_text(path, verdicts_text(store))


def csv_rows(path: str | Path) -> list[tuple[int, list[str]]]:
    """(line number, fields) of every record of a CSV file, read with the ``csv`` module.

    Quoted fields may hold line breaks; the line number is where the record starts.
    Raises FormatError naming the file for bytes that are not UTF-8.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            reader = csv.reader(fh)
            out, line = [], 1
            for row in reader:
                out.append((line, row))
                line = reader.line_num + 1
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except csv.Error as exc:
        raise FormatError(path, f"not a CSV file ({exc})", line=line) from None
    return out


def _parse_row(path, i: int, get: dict, store: VerdictStore, n_frames=None) -> tuple:
    from ..workspace.flags import check_frame  # here, not at the top: pop3d.workspace imports this module (cycle)

    frame = check_frame(path, get["frame"], i, n_frames)
    for col, part in (("bird", ""), ("body_part", get["body_part"])):
        try:
            store.check(frame, get["bird"], part)
        except Pop3dError as exc:
            raise FormatError(path, str(exc), line=i, column=col) from None
    try:
        verdict = normalise_verdict(get["verdict"])
    except Pop3dError as exc:
        raise FormatError(path, str(exc), line=i, column="verdict") from None
    return frame, get["bird"], get["body_part"], verdict, get.get("note", "")


def read_verdicts(path: str | Path, store: VerdictStore, n_frames: int | None = None) -> list[tuple]:
    """Parse a verdicts CSV into (frame, bird, body_part, verdict, note) rows for ``store``.

    Raises :class:`FormatError` naming the file, line and column for a missing
    column, a bad frame (not an integer, or outside ``0 .. n_frames-1`` when given),
    an unknown bird or body part, or an unknown verdict. Notes keep every character.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "verdicts file not found")
    numbered = csv_rows(path)
    if not numbered:
        return []
    rows = [r for _, r in numbered]
    head = [h.strip().lstrip("\ufeff") for h in rows[0]]
    missing = [c for c in _FIELDS[:4] if c not in head]
    if missing:
        raise FormatError(path, f"missing column(s) {', '.join(missing)} (have {','.join(head)})", line=1)
    pos = {c: head.index(c) for c in _FIELDS if c in head}
    out = []
    for i, row in numbered[1:]:
        if not any(v.strip() for v in row):
            continue
        row = row + [""] * (len(head) - len(row))
        get = {c: row[j].strip() for c, j in pos.items()}
        if "note" in pos:
            get["note"] = row[pos["note"]]  # free text: kept exactly
        out.append(_parse_row(path, i, get, store, n_frames))
    return out


def load_verdicts(path: str | Path, store: VerdictStore, n_frames: int | None = None) -> None:
    """Fill ``store`` from a verdicts CSV (no undo step: this is the saved state)."""
    for frame, bird, part, verdict, note in read_verdicts(path, store, n_frames):
        store._rows[store.check(frame, bird, part)] = (verdict, note)
