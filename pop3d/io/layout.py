"""Column grammar of the published CSVs, and file names of a sequence.

``col2D := birdID "_" point "_" (x|y)``, ``col3D := birdID "_" point "_" (x|y|z)``,
``colBBox := birdID "_BBox_" (x|y|w|h)``. Birds in ``Subjects`` order; per bird the
species' point order. Columns are parsed by matching whole suffixes against the
known point names (never ``str.strip`` character sets, the reference's bug).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

__all__ = [
    "columns_2d", "columns_3d", "columns_bbox", "parse_point_columns", "parse_bbox_columns",
    "infer_birds", "trial_name", "TRIAL_RE", "sequence_files", "BBOX_FIELDS", "WORKSPACE_NAME",
    "workspace_dir", "mocap_data_dir",
]

#: The reference pipeline's folder inside a sequence (raw mo-cap, marker templates, pop3d's
#: default workspace): the only place the name is spelled (``pop3d.workspace.DEFAULT_NAME``).
WORKSPACE_NAME = "POP3DAP_Data"

BBOX_FIELDS = ("x", "y", "w", "h")
TRIAL_RE = re.compile(r"^Sequence(?P<seq>\d+)_n(?P<n>\d{2,})_(?P<date>\d{8})$")


def workspace_dir(seq_dir: str | Path) -> Path:
    """``<sequence>/`` + :data:`WORKSPACE_NAME`: the reference's data folder, pop3d's default workspace."""
    return Path(seq_dir) / WORKSPACE_NAME


def mocap_data_dir(seq_dir: str | Path) -> Path:
    """``<sequence>/<WORKSPACE_NAME>/Data``: raw mo-cap (``Raw3DTrackingData.csv``) and ``<bird>.mp``."""
    return workspace_dir(seq_dir) / "Data"


def trial_name(sequence: int | str, n_birds: int, date: str) -> str:
    """``Sequence%s_n%02d_%s`` as in the reference reader."""
    return "Sequence%s_n%02d_%s" % (sequence, int(n_birds), date)


def columns_2d(birds, points) -> list[str]:
    """Column names of a Keypoint2D table: B x P x (x, y)."""
    return [f"{b}_{p}_{c}" for b in birds for p in points for c in "xy"]


def columns_3d(birds, points) -> list[str]:
    """Column names of a Keypoint3D table: B x P x (x, y, z)."""
    return [f"{b}_{p}_{c}" for b in birds for p in points for c in "xyz"]


def columns_bbox(birds) -> list[str]:
    """Column names of a BBox table: B x (x, y, w, h)."""
    return [f"{b}_BBox_{c}" for b in birds for c in BBOX_FIELDS]


def parse_point_columns(columns, birds, points, coords: str):
    """Map column names to (bird, point, coord) indices.

    Returns
    -------
    index : (len(columns), 3) int, -1 for columns that match nothing.
    unknown : list of str, the unmatched column names.
    """
    lookup = {f"{b}_{p}_{c}": (bi, pi, ci) for bi, b in enumerate(birds)
              for pi, p in enumerate(points) for ci, c in enumerate(coords)}
    index = np.full((len(columns), 3), -1, dtype=np.intp)
    unknown = []
    for j, col in enumerate(columns):
        hit = lookup.get(col)
        if hit is None:
            unknown.append(col)
        else:
            index[j] = hit
    return index, unknown


def parse_bbox_columns(columns, birds):
    """Like :func:`parse_point_columns` for BBox tables: (len(columns), 2) (bird, field)."""
    lookup = {f"{b}_BBox_{c}": (bi, ci) for bi, b in enumerate(birds)
              for ci, c in enumerate(BBOX_FIELDS)}
    index = np.full((len(columns), 2), -1, dtype=np.intp)
    unknown = []
    for j, col in enumerate(columns):
        hit = lookup.get(col)
        if hit is None:
            unknown.append(col)
        else:
            index[j] = hit
    return index, unknown


def infer_birds(columns, points, coords: str) -> list[str]:
    """Bird IDs found in column names, in order of first appearance."""
    suffixes = sorted((f"_{p}_{c}" for p in points for c in coords), key=len, reverse=True)
    birds: list[str] = []
    for col in columns:
        for s in suffixes:
            if col.endswith(s) and len(col) > len(s):
                b = col[: -len(s)]
                if b not in birds:
                    birds.append(b)
                break
    return birds


def sequence_files(seq_dir: str | Path, trial: str, cam: str) -> dict[str, Path]:
    """Paths of one camera's published files in a sequence folder."""
    d = Path(seq_dir)
    stem = f"{trial}-{cam}"
    return {
        "video": d / "Videos" / f"{stem}.mp4",
        "intrinsics": d / "CalibrationInfo" / f"{stem}-Intrinsics.p",
        "extrinsics": d / "CalibrationInfo" / f"{stem}-Extrinsics.p",
        "sync": d / "CalibrationInfo" / f"{stem}-SyncArray.p",
        "keypoint2d": d / "Annotation" / f"{stem}-Keypoint2D.csv",
        "keypoint2d_filtered": d / "Annotation" / f"{stem}-Keypoint2DFiltered.csv",
        "keypoint3d": d / "Annotation" / f"{stem}-Keypoint3D.csv",
        "bbox": d / "Annotation" / f"{stem}-BBox.csv",
    }
