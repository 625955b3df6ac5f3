"""Template status of each keypoint: ``<workspace>/Data/<trial>.template_status.csv``.

``pop3d run`` writes one row per bird and keypoint, columns ``bird, keypoint,
status, uncertainty_mm, n_views, reason``; ``status`` is ``good``, ``uncertain``
(placed, but its template uncertainty lies between the "good" and "refuse"
levels) or ``refused`` (not placed). Without the file nothing is uncertain.
``export --exclude-uncertain`` exports the uncertain keypoints as not labelled
(v = 0 in every view, no 3D), see :func:`drop_uncertain`.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path

import numpy as np

from ..errors import FormatError

__all__ = ["STATUSES", "status_path", "read_template_status", "drop_uncertain"]

STATUSES = ("good", "uncertain", "refused")
_REQUIRED = ("bird", "keypoint", "status")


def status_path(workspace, trial: str) -> Path:
    """``<workspace>/Data/<trial>.template_status.csv``."""
    return Path(workspace) / "Data" / f"{trial}.template_status.csv"


def read_template_status(path, birds, keypoint_names) -> dict[str, np.ndarray]:
    """Read a template status file.

    Parameters
    ----------
    path : Path
    birds : sequence of str, (B,) bird IDs of the sequence.
    keypoint_names : sequence of str, (K,) keypoint names of the body plan.

    Returns
    -------
    dict of status -> (B, K) bool; (bird, keypoint) pairs the file does not list are
    in none of them.

    Raises
    ------
    FormatError
        Not UTF-8, a missing column, an unknown bird, keypoint or status (naming the line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text ({exc.reason})") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [c for c in _REQUIRED if c not in header]
    if missing:
        raise FormatError(path, f"missing column(s) {', '.join(missing)} (have {header})", line=1)
    bi = {b: i for i, b in enumerate(birds)}
    ki = {k: i for i, k in enumerate(keypoint_names)}
    out = {s: np.zeros((len(birds), len(keypoint_names)), dtype=bool) for s in STATUSES}
    for line, row in enumerate(reader, start=2):
        row = {(k or "").strip(): (v or "").strip() if isinstance(v, str) else "" for k, v in
               row.items()}
        if not any(row.values()):
            continue
        for col, table, what in (("bird", bi, "bird"), ("keypoint", ki, "keypoint")):
            if row[col] not in table:
                raise FormatError(path, f"unknown {what} {row[col]!r}; known: "
                                        f"{', '.join(table)}", line=line, column=col)
        status = row["status"].lower()
        if status not in out:
            raise FormatError(path, f"status {row['status']!r} is not one of "
                                    f"{', '.join(STATUSES)}", line=line, column="status")
        out[status][bi[row["bird"]], ki[row["keypoint"]]] = True
    return out


def drop_uncertain(src):
    """A copy of an export source whose uncertain keypoints are not labelled.

    The keypoints in ``src.uncertain`` (B, K) become NaN in 2D and 3D and get
    visibility 0 in every frame and view; gaps are recomputed without them.
    Returns ``src`` itself when nothing is uncertain.
    """
    unc = getattr(src, "uncertain", None)
    if unc is None or not unc.any():
        return src
    p2 = np.where(unc[None, None, ..., None], np.nan, src.points2d)
    vis = np.where(unc[None, None], 0, src.visibility).astype(src.visibility.dtype)
    gap, p3 = src.gap, src.points3d
    if p3 is not None:
        p3 = np.where(unc[None, ..., None], np.nan, p3)
        missing = np.isnan(p3).any(axis=-1)
        gap = (missing & ~missing.all(axis=0)[None]).any(axis=-1)
    return dataclasses.replace(src, points2d=p2, visibility=vis, points3d=p3, gap=gap)
