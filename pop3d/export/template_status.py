"""Template status of each keypoint: ``<workspace>/Data/<trial>.template_status.csv``.

``pop3d run`` writes one row per bird and keypoint, columns ``bird, keypoint,
status, uncertainty_mm, n_views, reason``; ``status`` is ``good``, ``uncertain``
(placed, but its template uncertainty lies between the "good" and "refuse"
levels) or ``refused`` (not placed). Without the file nothing is uncertain.
``export --exclude-uncertain`` exports the uncertain keypoints as not labelled
(v = 0 in every view, no 3D), see :func:`drop_uncertain`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..pipeline.template_files import read_template_status as _read_status_rows

__all__ = ["STATUSES", "status_path", "read_template_status", "drop_uncertain"]

STATUSES = ("good", "uncertain", "refused")


def status_path(workspace, trial: str) -> Path:
    """``<workspace>/Data/<trial>.template_status.csv``."""
    return Path(workspace) / "Data" / f"{trial}.template_status.csv"


def read_template_status(path, birds, keypoint_names) -> dict[str, np.ndarray]:
    """The status file as masks over this sequence's birds and keypoints.

    The file is read by its one reader, :func:`pop3d.pipeline.template_files.read_template_status`.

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
        A malformed file, or a bird or keypoint this sequence does not have (naming the line).
    """
    rows = _read_status_rows(path)
    bi = {b: i for i, b in enumerate(birds)}
    ki = {k: i for i, k in enumerate(keypoint_names)}
    out = {s: np.zeros((len(birds), len(keypoint_names)), dtype=bool) for s in STATUSES}
    for line, ((bird, kp), row) in enumerate(rows.items(), start=2):
        for value, col, table in ((bird, "bird", bi), (kp, "keypoint", ki)):
            if value not in table:
                raise FormatError(path, f"unknown {col} {value!r}; known: {', '.join(table)}",
                                  line=line, column=col)
        out[row["status"]][bi[bird], ki[kp]] = True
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
