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
from .layout import TRIAL_RE, trial_name

__all__ = ["METADATA_NAME", "METADATA_HEADER", "read_metadata", "write_metadata",
           "sequence_dir", "find_sequences", "metadata_row_for"]

METADATA_NAME = "Pop3DMetadata.csv"
METADATA_HEADER = ["Sequence", "ViconTrial", "SonyVideoName", "IndividualNum", "Date", "Subjects"]


def read_metadata(path) -> list[dict]:
    """Rows of a metadata CSV as dicts of strings (``Subjects`` split into a list)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    reader = csv.DictReader(io.StringIO(text))
    missing = [h for h in ("Sequence", "IndividualNum", "Date", "Subjects")
               if h not in (reader.fieldnames or [])]
    if missing:
        raise FormatError(path, f"missing column(s) {missing}; expected header "
                                f"{','.join(METADATA_HEADER)}", line=1)
    rows = []
    for i, row in enumerate(reader, start=2):
        if not any((v or "").strip() for v in row.values()):
            continue
        subjects = [s.strip() for s in (row.get("Subjects") or "").split(";") if s.strip()]
        try:
            n = int(row["IndividualNum"])
        except (TypeError, ValueError):
            raise FormatError(path, f"IndividualNum {row['IndividualNum']!r} is not an integer",
                              line=i, column="IndividualNum") from None
        if n != len(subjects):
            raise FormatError(path, f"IndividualNum is {n} but Subjects lists {len(subjects)} birds",
                              line=i, column="Subjects")
        date = (row.get("Date") or "").strip()
        if len(date) != 8 or not date.isdigit():
            raise FormatError(path, f"Date {date!r} is not DDMMYYYY", line=i, column="Date")
        rec = {k: (v or "").strip() for k, v in row.items() if k is not None}
        rec["Subjects"] = subjects
        rec["TrialName"] = trial_name(rec["Sequence"], n, date)
        rec["_line"] = i
        rows.append(rec)
    return rows


def write_metadata(path, rows) -> Path:
    """Write rows (dicts; ``Subjects`` a list or ``;``-string) with the published header."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(METADATA_HEADER)
    for r in rows:
        subj = r["Subjects"]
        subj = ";".join(subj) if not isinstance(subj, str) else subj
        w.writerow([r.get("Sequence", ""), r.get("ViconTrial", ""), r.get("SonyVideoName", ""),
                    r.get("IndividualNum", len(subj.split(";"))), r.get("Date", ""), subj])
    return write_text(path, buf.getvalue())


def sequence_dir(root, row: dict) -> Path:
    """``<root>/Pigeon%02d/<TrialName>`` for a metadata row."""
    return Path(root) / ("Pigeon%02d" % int(row["IndividualNum"])) / row["TrialName"]


def find_sequences(root) -> list[Path]:
    """Sequence folders of a dataset root (from its metadata, else by folder name)."""
    root = Path(root)
    meta = root / METADATA_NAME
    if meta.exists():
        return [sequence_dir(root, r) for r in read_metadata(meta)]
    found = sorted(p for p in root.glob("*/*") if p.is_dir() and TRIAL_RE.match(p.name))
    if not found:
        raise Pop3dError(f"{root}: no {METADATA_NAME} and no Sequence*_n*_* folders found")
    return found


def metadata_row_for(seq_dir) -> dict | None:
    """The metadata row of a sequence folder, looked up two levels up (None if absent)."""
    seq_dir = Path(seq_dir)
    meta = seq_dir.parent.parent / METADATA_NAME
    if not meta.exists():
        return None
    for r in read_metadata(meta):
        if r["TrialName"] == seq_dir.name:
            return r
    return None
