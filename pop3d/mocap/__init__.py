"""Mo-cap import: raw marker trajectories, independent of the file they came from, and their readers.

This module holds ``MocapData`` (trajectories in world mm) and ``check_frame_order``. Submodules:

vicon      Vicon Nexus CSV reader (``read_vicon_csv``)
c3d        C3D reader and writer (``read_c3d``, ezc3d)
importers  ``read_mocap``: Vicon CSV, C3D or Raw3DTrackingData.csv by content
assign     marker-to-bird/body assignment, marker templates from a calm stretch
swaps      label-swap detection and repair
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from pop3d.errors import FormatError

__all__ = ["MocapData", "check_frame_order"]


def check_frame_order(frames: ArrayLike, path: str | Path | None, first_line: int | None = None, column: str = "Frame") -> None:
    """Refuse mo-cap frame numbers that repeat or go backwards.

    Unsorted or repeated frames would map video frames to the wrong mo-cap rows and give
    an all-NaN propagation; the reader refuses them instead, naming the line.

    Parameters
    ----------
    frames : (T,) int
        The file's frame numbers, in file order.
    path : str or Path
        The file, for the message.
    first_line : int, optional
        1-based line of the first data row (``None``: lines are not named).
    """
    f = np.asarray(frames, dtype=np.int64).ravel()
    step = np.diff(f)
    if not (step <= 0).any():
        return
    k = int(np.argmax(step <= 0)) + 1
    what = "a repeated frame" if step[k - 1] == 0 else "unsorted"
    raise FormatError(path, f"frame numbers do not increase ({f[k - 1]} then {f[k]}: {what}); "
                            "sort the export or remove the repeated rows",
                      line=None if first_line is None else first_line + k, column=column)


@dataclass
class MocapData:
    """Marker trajectories.

    Attributes
    ----------
    labels : list of str
        (M,) marker names as in the file (e.g. ``452_0107_hd1`` or ``Subject:Marker``).
    points : (T, M, 3) float64
        World mm, NaN = not seen.
    frames : (T,) int64
        The file's own frame numbers (Vicon counts from 1 at the trial start).
    rate : float
        Frames per second (Hz).
    source : str
        File it was read from.
    """
    labels: list[str]
    points: np.ndarray
    frames: np.ndarray
    rate: float = 100.0
    source: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.points = np.asarray(self.points, dtype=np.float64)
        self.frames = np.asarray(self.frames, dtype=np.int64).ravel()
        self.labels = list(self.labels)
        t, m = self.points.shape[:2]
        if self.points.ndim != 3 or self.points.shape[2] != 3:
            raise ValueError(f"mo-cap points must be (T, M, 3), got {self.points.shape}")
        if len(self.labels) != m or self.frames.size != t:
            raise ValueError(f"mo-cap shapes disagree: {len(self.labels)} labels, "
                             f"{self.frames.size} frames, points {self.points.shape}")

    @property
    def first_frame(self) -> int:
        """The file's frame number of the first row."""
        return int(self.frames[0]) if self.frames.size else 0

    @property
    def n_frames(self) -> int:
        """T."""
        return int(self.frames.size)

    def index(self, label: str) -> int:
        """Column of a marker label."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"no marker {label!r} in {self.source or 'mo-cap data'}") from None

    def select(self, labels: Sequence[str]) -> np.ndarray:
        """(T, len(labels), 3) trajectories of the named markers (NaN for unknown names)."""
        out = np.full((self.n_frames, len(labels), 3), np.nan)
        pos = {n: i for i, n in enumerate(self.labels)}
        for j, n in enumerate(labels):
            if n in pos:
                out[:, j] = self.points[:, pos[n]]
        return out

    def row_of(self, frames: ArrayLike) -> np.ndarray:
        """Row indices of file frame numbers (assumes consecutive frames); -1 if absent."""
        f = np.asarray(frames, dtype=np.int64)
        rows = f - self.first_frame
        ok = (rows >= 0) & (rows < self.n_frames)
        rows = np.where(ok, rows, -1)
        if ok.any() and not np.array_equal(self.frames[rows[ok]], f[ok]):
            pos = {int(v): i for i, v in enumerate(self.frames)}
            rows = np.array([pos.get(int(v), -1) for v in f.ravel()]).reshape(f.shape)
        return rows
