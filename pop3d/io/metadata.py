"""``Pop3DMetadata.csv`` at the dataset root, and locating sequences.

Header ``Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects``. Every
column is kept as a string (``Date`` is ``DDMMYYYY`` with a leading zero), and
``Subjects`` is ``;``-separated bird IDs whose order is the CSV column order.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from ..atomic import write_text
from ..errors import FormatError, Pop3dError
from ..names import check_name
from .layout import TRIAL_RE, trial_name

__all__ = ["METADATA_NAME", "METADATA_HEADER", "read_metadata", "write_metadata",
           "sequence_dir", "find_sequences", "metadata_row_for"]

METADATA_NAME = "Pop3DMetadata.csv"
METADATA_HEADER = ["Sequence", "ViconTrial", "SonyVideoName", "IndividualNum", "Date", "Subjects"]


def read_metadata(path: str | Path) -> list[dict]:
    """Rows of a metadata CSV as dicts of strings (``Subjects`` split into a list).

    Bird IDs (``Subjects``) and the trial name they form with ``Sequence`` and ``Date``
    become folder and file names, so each is checked with :func:`pop3d.names.check_name`.

    Raises
    ------
    FormatError
        Naming the file, line and column: not UTF-8, not CSV, missing columns, a bad
        count, date or name.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        fieldnames = reader.fieldnames or []
        missing = [h for h in ("Sequence", "IndividualNum", "Date", "Subjects") if h not in fieldnames]
        if missing:
            raise FormatError(path, f"missing column(s) {missing}; expected header "
                                    f"{','.join(METADATA_HEADER)}", line=1)
        return [rec for rec in (_metadata_row(path, row, reader.line_num) for row in reader)
                if rec is not None]
    except csv.Error as exc:
        raise FormatError(path, f"not a valid CSV: {exc}", line=reader.line_num) from None


def _metadata_row(path: Path, row: dict, i: int) -> dict | None:
    """One checked metadata row (None for a blank row); ``i`` is its line."""
    if None in row:
        raise FormatError(path, f"{len(row) - 1 + len(row[None])} fields, expected {len(row) - 1}",
                          line=i)
    if not any((v or "").strip() for v in row.values()):
        return None
    subjects = [s.strip() for s in (row.get("Subjects") or "").split(";") if s.strip()]
    for s in subjects:
        check_name(s, "bird", path, line=i, column="Subjects")
    if len(set(subjects)) != len(subjects):
        raise FormatError(path, "Subjects lists a bird twice", line=i, column="Subjects")
    raw_n = (row["IndividualNum"] or "").strip()
    if not (raw_n.isascii() and raw_n.isdigit() and len(raw_n) <= 4):
        raise FormatError(path, f"IndividualNum {row['IndividualNum']!r} is not an integer",
                          line=i, column="IndividualNum")
    n = int(raw_n)
    if n != len(subjects):
        raise FormatError(path, f"IndividualNum is {n} but Subjects lists {len(subjects)} birds",
                          line=i, column="Subjects")
    date = (row.get("Date") or "").strip()
    if len(date) != 8 or not (date.isascii() and date.isdigit()):
        raise FormatError(path, f"Date {date!r} is not DDMMYYYY", line=i, column="Date")
    rec = {k: (v or "").strip() for k, v in row.items() if k is not None}
    seq = rec["Sequence"]
    if not (seq.isascii() and seq.isdigit() and len(seq) <= 9):
        raise FormatError(path, f"Sequence {seq!r} is not a sequence number", line=i, column="Sequence")
    rec["Subjects"] = subjects
    rec["TrialName"] = check_name(trial_name(seq, n, date), "sequence", path, line=i,
                                  column="Sequence")
    rec["_line"] = i
    return rec


def write_metadata(path: str | Path, rows, files=None) -> Path:
    """Write rows (dicts; ``Subjects`` a list or ``;``-string) with the published header.

    With ``files`` (a :class:`pop3d.atomic.FileSet`) the file is staged in that set.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(METADATA_HEADER)
    for r in rows:
        subj = r["Subjects"]
        subj = ";".join(subj) if not isinstance(subj, str) else subj
        w.writerow([r.get("Sequence", ""), r.get("ViconTrial", ""), r.get("SonyVideoName", ""),
                    r.get("IndividualNum", len(subj.split(";"))), r.get("Date", ""), subj])
    if files is not None:
        return files.write_text(path, buf.getvalue())
    return write_text(path, buf.getvalue())


def sequence_dir(root: str | Path, row: dict) -> Path:
    """``<root>/Pigeon%02d/<TrialName>`` for a metadata row."""
    return Path(root) / ("Pigeon%02d" % int(row["IndividualNum"])) / row["TrialName"]


def find_sequences(root: str | Path) -> list[Path]:
    """Sequence folders of a dataset root (from its metadata, else by folder name)."""
    root = Path(root)
    meta = root / METADATA_NAME
    if meta.exists():
        return [sequence_dir(root, r) for r in read_metadata(meta)]
    found = sorted(p for p in root.glob("*/*") if p.is_dir() and TRIAL_RE.match(p.name))
    if not found:
        raise Pop3dError(f"{root}: no {METADATA_NAME} and no Sequence*_n*_* folders found")
    return found


def metadata_row_for(seq_dir: str | Path) -> dict | None:
    """The metadata row of a sequence folder, looked up two levels up (None if absent)."""
    seq_dir = Path(seq_dir)
    meta = seq_dir.parent.parent / METADATA_NAME
    if not meta.exists():
        return None
    for r in read_metadata(meta):
        if r["TrialName"] == seq_dir.name:
            return r
    return None
