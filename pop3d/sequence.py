"""A sequence: cameras, birds and their points for every video frame.

Arrays (see docs/architecture.md for the conventions):

* ``points3d``: (F, B, P, 3) float64, world mm, NaN = missing. 3D is stored once
  (the published files repeat it per camera; the reader takes Cam1's and checks
  the others).
* ``points2d``: (C, F, B, P, 2) float64, px (OpenCV convention), NaN = missing.
* ``points2d_filtered``: the same from ``Keypoint2DFiltered`` (or None).
* ``bbox``: (C, F, B, 4) float64, x, y, w, h in px (published rule, see pop3d.bbox).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera
from .species import Species
from .sync import SyncMap

__all__ = ["Sequence"]


@dataclass
class Sequence:
    """One recording (trial) in the 3D-POP layout.

    Attributes
    ----------
    name : str
        Trial name, e.g. ``Sequence1_n01_01072022``.
    path : Path
        The sequence folder.
    species : Species
    birds : list of str
        (B,) identities in the metadata ``Subjects`` order.
    cameras : list of Camera
        (C,) in Cam1..CamN order.
    points3d, points2d, points2d_filtered, bbox : arrays, see the module docstring.
    sync : list of SyncMap or None
        (C,) per-camera flash tables (None where the pickle is missing).
    frame_counts : list of int
        Rows per camera in its Keypoint2D table (or video frames when no table).
    video_paths : list of Path
    metadata : dict of str
        The row of ``Pop3DMetadata.csv`` (strings), empty if there is none.
    problems : list of str
        Warnings found while reading (data still usable).
    """

    name: str
    path: Path | None
    species: Species
    birds: list[str]
    cameras: list[Camera]
    points3d: np.ndarray
    points2d: np.ndarray
    bbox: np.ndarray
    points2d_filtered: np.ndarray | None = None
    sync: list[SyncMap | None] = field(default_factory=list)
    frame_counts: list[int] = field(default_factory=list)
    video_paths: list[Path | None] = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        """F, video frames (the longest camera)."""
        return int(self.points2d.shape[1]) if self.points2d.ndim == 5 else int(self.points3d.shape[0])

    @property
    def point_names(self) -> tuple[str, ...]:
        """(P,) point names, published order."""
        return self.species.point_names

    @property
    def camera_names(self) -> list[str]:
        """(C,) camera names."""
        return [c.name for c in self.cameras]

    @property
    def date(self) -> str:
        """Recording day (DDMMYYYY) from the metadata or the trial name."""
        if self.metadata.get("Date"):
            return self.metadata["Date"]
        return self.name.rsplit("_", 1)[-1]

    def keypoints3d(self) -> np.ndarray:
        """(F, B, K, 3) world mm: the keypoints only, in annotation order."""
        return self.points3d[:, :, self.species.keypoint_point_index]

    def missing_fraction(self) -> np.ndarray:
        """(B, NB) fraction of frames where each rigid body has no 3D."""
        sp = self.species
        out = np.zeros((len(self.birds), len(sp.bodies)))
        for bi in range(len(sp.bodies)):
            idx = sp.body_marker_index(bi)
            miss = np.any(np.isnan(self.points3d[:, :, idx, 0]), axis=2)
            out[:, bi] = miss.mean(axis=0) if miss.size else 0.0
        return out

    def summary(self) -> dict:
        """A JSON-friendly summary (used by ``pop3d info``)."""
        sp = self.species
        miss = self.missing_fraction()
        return {
            "name": self.name,
            "path": str(self.path),
            "species": sp.name,
            "birds": list(self.birds),
            "points_per_bird": sp.n_points,
            "cameras": [
                {"name": c.name, "size": list(c.size), "frames": n,
                 "fx": round(float(c.K[0, 0]), 3), "fy": round(float(c.K[1, 1]), 3),
                 "center_mm": [round(float(v), 1) for v in c.center],
                 "sync_flashes": (len(s.video_frames) if s is not None else 0)}
                for c, n, s in zip(self.cameras, self.frame_counts,
                                   self.sync or [None] * len(self.cameras))],
            "frames": self.n_frames,
            "missing_3d_fraction": {
                b: {body.prefix: round(float(miss[i, j]), 4) for j, body in enumerate(sp.bodies)}
                for i, b in enumerate(self.birds)},
            "problems": list(self.problems),
        }
