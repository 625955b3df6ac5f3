"""QA flags (``QA/flags.csv``): the table and its one reader and writer.

One row per (video frame, bird, body part, reason): ``frame,bird,body_part,reason,score``.
Read with the ``csv`` module (any characters in a field round-trip); a frame outside
``0 .. F-1`` is refused naming the file and line, the rule of every workspace reader.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError

__all__ = ["Flags", "FLAG_FIELDS", "read_flags_table", "flags_text", "check_frame"]

FLAG_FIELDS = ["frame", "bird", "body_part", "reason", "score"]
_WHOLE_BIRD = ("", "nan", "all", "bird")


def check_frame(path: str | Path, text: str, line: int, n_frames: int | None, column: str = "frame") -> int:
    """The one rule for frame numbers in workspace files: an integer in ``0 .. n_frames-1``.

    Raises
    ------
    FormatError
        Naming the file, line and column.
    """
    try:
        v = float(str(text).strip())
        if not np.isfinite(v) or v != round(v):
            raise ValueError
        frame = int(v)
    except ValueError:
        raise FormatError(path, f"frame must be an integer, got {text!r}", line=line, column=column) from None
    if frame < 0 or (n_frames is not None and frame >= n_frames):
        top = "" if n_frames is None else f"{n_frames - 1}"
        raise FormatError(path, f"frame {frame} is outside 0..{top} (the sequence's video frames)",
                          line=line, column=column)
    return frame


@dataclass(frozen=True)
class Flags:
    """QA flags, one row per (video frame, bird, body part, reason).

    Attributes
    ----------
    frame : (N,) int64
        Video frame index.
    bird : (N,) int64
        Index into the session's birds; -1 for a flag of the whole frame (empty ``bird``).
    body : (N,) int64
        Index into ``species.bodies``; -1 when the flag is for the whole bird.
    reason : (N,) str (object)
        Why the frame was flagged (e.g. ``"gesd_detector"``, ``"fit_residual"``).
    score : (N,) float64
        The flag's score (NaN when not given).
    """

    frame: np.ndarray
    bird: np.ndarray
    body: np.ndarray
    reason: np.ndarray
    score: np.ndarray

    @classmethod
    def empty(cls) -> Flags:
        """A table without rows."""
        i = np.zeros(0, np.int64)
        return cls(i, i.copy(), i.copy(), np.zeros(0, object), np.zeros(0))

    def __len__(self) -> int:
        return int(self.frame.size)

    @property
    def reasons(self) -> tuple[str, ...]:
        """Distinct reasons, sorted."""
        return tuple(sorted(set(self.reason.tolist())))

    def frame_mask(self, n_frames: int) -> np.ndarray:
        """(F,) bool: frames with at least one flag."""
        out = np.zeros(int(n_frames), bool)
        ok = (self.frame >= 0) & (self.frame < n_frames)
        out[self.frame[ok]] = True
        return out


def read_flags_table(path: str | Path, birds, species, n_frames: int | None = None) -> Flags:
    """Read a QA flags CSV (``frame,bird,body_part,reason[,score]``).

    Parameters
    ----------
    path : str or Path
        The ``QA/flags.csv`` file.
    birds : sequence of str
        Bird IDs in session order (``bird`` column values are looked up here).
    species : pop3d.species.Species
        For the ``body_part`` prefixes.
    n_frames : int, optional
        F; a frame outside ``0 .. F-1`` is refused.

    Raises
    ------
    FormatError
        Naming the file, line and column for a missing column, an unknown bird
        or body part, a non-integer or out-of-range frame, a non-numeric score,
        or bytes that are not UTF-8.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    if not rows:
        raise FormatError(path, "empty file: expected a header frame,bird,body_part,reason,score", line=1)
    head = [h.strip().lstrip("\ufeff") for h in rows[0]]
    for col in FLAG_FIELDS[:4]:
        if col not in head:
            raise FormatError(path, f"missing column {col!r} (have {head})", line=1)
    pos = {c: head.index(c) for c in FLAG_FIELDS if c in head}
    bird_pos = {b: i for i, b in enumerate(birds)} | {"": -1}
    body_pos = {b.prefix: i for i, b in enumerate(species.bodies)} | {k: -1 for k in _WHOLE_BIRD}
    cols: dict[str, list] = {c: [] for c in FLAG_FIELDS}
    for line, row in enumerate(rows[1:], start=2):
        if not any(v.strip() for v in row):
            continue
        row = row + [""] * (len(head) - len(row))
        get = {c: row[j].strip() for c, j in pos.items()}
        cols["frame"].append(check_frame(path, get["frame"], line, n_frames))
        cols["bird"].append(_lookup(bird_pos, get["bird"], path, line, "bird"))
        cols["body_part"].append(_lookup(body_pos, get["body_part"], path, line, "body_part"))
        cols["reason"].append(row[pos["reason"]])
        try:
            cols["score"].append(float(get["score"]) if get.get("score") else np.nan)
        except ValueError:
            raise FormatError(path, f"score must be a number, got {get['score']!r}", line=line,
                              column="score") from None
    return Flags(np.array(cols["frame"], np.int64), np.array(cols["bird"], np.int64),
                 np.array(cols["body_part"], np.int64), np.array(cols["reason"], object),
                 np.array(cols["score"], np.float64))


def _lookup(table: dict, value: str, path, line: int, column: str) -> int:
    if value not in table:
        raise FormatError(path, f"unknown {column} {value!r} (known: {sorted(k for k in table if k)})",
                          line=line, column=column)
    return table[value]


def flags_text(table) -> str:
    """The CSV text of a flags table (a pandas DataFrame with :data:`FLAG_FIELDS` columns)."""
    buf = io.StringIO()
    table.to_csv(buf, index=False, columns=FLAG_FIELDS, lineterminator="\n")
    return buf.getvalue()
