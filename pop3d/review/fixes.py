"""Per-frame manual keypoint corrections that survive re-propagation.

A *fix* is the corrected 3D position of one keypoint of one bird at one video
frame (world mm), usually triangulated from clicks (:mod:`pop3d.annotation.live`).
Fixes live in the workspace (``QA/fixes.csv``: ``frame,bird,keypoint,x,y,z``)
apart from the propagated results, and :func:`apply_fixes` lays them on top of
whatever the propagation produced, so running propagation again (new template,
new poses) never loses them.

Changes go through :class:`SetFix` (undoable); :attr:`FixStore.changed` fires
on each change.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
from psygnal import Signal

from ..atomic import write_text
from ..errors import FormatError, Pop3dError
from .verdicts import csv_rows

__all__ = ["FixStore", "SetFix", "apply_fixes", "read_fixes", "write_fixes", "load_fixes", "fixes_text"]

_FIELDS = ["frame", "bird", "keypoint", "x", "y", "z"]


class FixStore:
    """Manual corrections, keyed by (frame, bird, keypoint).

    Parameters
    ----------
    birds : sequence of str, (B,) bird IDs
    keypoints : sequence of str, (K,) keypoint names
    """
    changed = Signal(int, str)  # video frame, bird

    def __init__(self, birds, keypoints):
        self.birds, self.keypoints = list(birds), list(keypoints)
        self._pts: dict[tuple[int, str, str], np.ndarray] = {}

    def check(self, frame, bird, keypoint) -> tuple[int, str, str]:
        """Normalised key (Pop3dError for unknown names or a negative frame)."""
        frame = int(frame)
        if frame < 0:
            raise Pop3dError(f"video frame {frame} is negative")
        if str(bird) not in self.birds:
            raise Pop3dError(f"unknown bird {bird!r}; known: {', '.join(self.birds)}")
        if str(keypoint) not in self.keypoints:
            raise Pop3dError(f"unknown keypoint {keypoint!r}; known: {', '.join(self.keypoints)}")
        return frame, str(bird), str(keypoint)

    def get(self, frame, bird, keypoint) -> np.ndarray | None:
        """(3,) float64 world mm, or None."""
        v = self._pts.get(self.check(frame, bird, keypoint))
        return None if v is None else v.copy()

    def __len__(self) -> int:
        return len(self._pts)

    def rows(self) -> list[tuple[int, str, str, np.ndarray]]:
        """(frame, bird, keypoint, (3,) mm) sorted by frame, bird order, keypoint order."""
        bo = {b: i for i, b in enumerate(self.birds)}
        ko = {k: i for i, k in enumerate(self.keypoints)}
        keys = sorted(self._pts, key=lambda k: (k[0], bo[k[1]], ko[k[2]]))
        return [(*k, self._pts[k].copy()) for k in keys]

    def arrays(self):
        """Fixes as arrays.

        Returns
        -------
        frames : (N,) int64
        birds : (N,) int64, index into ``birds``
        keypoints : (N,) int64, index into ``keypoints``
        points : (N, 3) float64, world mm
        """
        rows = self.rows()
        f = np.array([r[0] for r in rows], np.int64)
        b = np.array([self.birds.index(r[1]) for r in rows], np.int64)
        k = np.array([self.keypoints.index(r[2]) for r in rows], np.int64)
        p = np.array([r[3] for r in rows], np.float64).reshape(-1, 3)
        return f, b, k, p

    def _put(self, key, value) -> None:
        if value is None:
            self._pts.pop(key, None)
        else:
            self._pts[key] = np.asarray(value, np.float64).reshape(3).copy()
        self.changed.emit(key[0], key[1])


class SetFix:
    """Set (or remove, ``point=None``) the corrected 3D position of one keypoint; undoable."""

    merge_key = None

    def __init__(self, store: FixStore, frame, bird, keypoint, point):
        self.store = store
        self.key = store.check(frame, bird, keypoint)
        if point is not None:
            point = np.asarray(point, np.float64).reshape(3)
            if not np.isfinite(point).all():
                raise Pop3dError(f"fix of {keypoint} at frame {frame}: point {point.tolist()} is not finite")
        self.new = point
        self.old = store._pts.get(self.key)
        self.text = f"{'fix' if point is not None else 'remove fix of'} {self.key[2]} of {self.key[1]} " \
                    f"frame {self.key[0]}"

    def redo(self) -> None:
        """Apply the new point."""
        self.store._put(self.key, self.new)

    def undo(self) -> None:
        """Restore the previous point."""
        self.store._put(self.key, self.old)


def apply_fixes(points3d, points2d, cameras, keypoint_point_index, store: FixStore, birds=None, frames=None):
    """Lay the fixes over propagated results (copies; the inputs are not changed).

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing
    points2d : (C, F, B, P, 2) float64, px, NaN = missing or not visible
    cameras : sequence of C Camera
    keypoint_point_index : (K,) int, index of each keypoint into P
    store : FixStore
    birds : sequence of str, (B,) bird order of the arrays (default ``store.birds``)
    frames : (F,) int, video frame of each array row (default 0 .. F-1)

    Returns
    -------
    points3d : (F, B, P, 3) float64, with fixed keypoints replaced
    points2d : (C, F, B, P, 2) float64, fixed keypoints reprojected; NaN where the
        fixed point is behind the camera or outside the image (the published rule)
    """
    p3 = np.array(points3d, np.float64, copy=True)
    p2 = np.array(points2d, np.float64, copy=True)
    f, b, k, X = store.arrays()
    if birds is not None:
        pos = {name: i for i, name in enumerate(birds)}
        b = np.array([pos.get(store.birds[i], -1) for i in b], np.int64)
    if frames is not None:
        row = {int(v): i for i, v in enumerate(np.asarray(frames).reshape(-1))}
        f = np.array([row.get(int(v), -1) for v in f], np.int64)
    ok = (f >= 0) & (f < p3.shape[0]) & (b >= 0)
    f, b, X = f[ok], b[ok], X[ok]
    p = np.asarray(keypoint_point_index, np.int64)[k[ok]]
    if not len(f):
        return p3, p2
    p3[f, b, p] = X
    for c, cam in enumerate(cameras):
        uv = cam.project(X)
        W, H = cam.size
        vis = cam.in_front(X) & (uv[:, 0] >= 0) & (uv[:, 0] <= W) & (uv[:, 1] >= 0) & (uv[:, 1] <= H)
        p2[c, f, b, p] = np.where(vis[:, None], uv, np.nan)
    return p3, p2


def fixes_text(store: FixStore) -> str:
    """The CSV text of every fix, full float precision."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_FIELDS)
    for frame, bird, kp, X in store.rows():
        w.writerow([frame, bird, kp, *(repr(float(v)) for v in X)])
    return buf.getvalue()


def write_fixes(path: str | Path, store: FixStore) -> Path:
    """Write every fix to ``path`` (``QA/fixes.csv``), atomically, full float precision."""
    return write_text(path, fixes_text(store))


def read_fixes(path: str | Path, store: FixStore, n_frames: int | None = None) -> list[tuple]:
    """Parse a fixes CSV into (frame, bird, keypoint, (3,) mm) rows; FormatError names file and line.

    A frame outside ``0 .. n_frames-1`` (when given) is refused.
    """
    from ..workspace.flags import check_frame  # here, not at the top: pop3d.workspace imports this module (cycle)

    path = Path(path)
    if not path.exists():
        raise FormatError(path, "fixes file not found")
    numbered = csv_rows(path)
    if not numbered:
        return []
    if [h.strip().lstrip("\ufeff") for h in numbered[0][1]] != _FIELDS:
        raise FormatError(path, f"header must be {','.join(_FIELDS)}", line=1)
    out = []
    for i, row in numbered[1:]:
        if not any(v.strip() for v in row):
            continue
        if len(row) != len(_FIELDS):
            raise FormatError(path, f"expected {len(_FIELDS)} fields, got {len(row)}", line=i)
        frame = check_frame(path, row[0], i, n_frames)
        try:
            key = store.check(frame, row[1].strip(), row[2].strip())
            X = np.array([float(v) for v in row[3:]])
            if not np.isfinite(X).all():
                raise Pop3dError(f"point {X.tolist()} is not finite")
        except (Pop3dError, ValueError) as exc:
            raise FormatError(path, str(exc), line=i) from None
        out.append((*key, X))
    return out


def load_fixes(path: str | Path, store: FixStore, n_frames: int | None = None) -> None:
    """Fill ``store`` from a fixes CSV (no undo step: this is the saved state)."""
    for frame, bird, kp, X in read_fixes(path, store, n_frames):
        store._pts[(frame, bird, kp)] = X
