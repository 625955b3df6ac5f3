"""The store of manual 2D clicks: (camera, video frame, bird, keypoint) -> pixel or "not visible".

Every change goes through a command (:class:`SetPoint`, :class:`SetPoints`,
:class:`ClearPoints`) pushed on a :class:`pop3d.state.history.History`, so it can
be undone; the GUI uses the same commands. ``AnnotationStore.changed(cam, frame)``
fires on every change.

Files:

* native ``T.annotations.csv`` (written by :func:`write_annotations`): one row per
  annotated entry, explicit columns ``camera,frame,bird,keypoint,x,y,state`` with
  ``state`` = ``clicked`` or ``not_visible`` (x, y empty then); sub-pixel values.
* reference ``CamN_T.csv`` (:func:`read_reference_csv`, :func:`write_reference_csv`):
  ``frame,<bird>_<kp>_x,<bird>_<kp>_y,...``; (0, 0) = not annotated; the reference
  tool wrote integer pixels and has no "not visible" (written as 0, 0).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
from psygnal import Signal

from pop3d.atomic import write_text
from pop3d.errors import FormatError, Pop3dError

__all__ = ["AnnotationStore", "SetPoint", "SetPoints", "ClearPoints", "NOT_VISIBLE",
           "read_annotations", "write_annotations", "read_reference_csv", "write_reference_csv"]

NOT_VISIBLE = "not_visible"
_EMPTY, _CLICKED, _HIDDEN = 0, 1, 2


class AnnotationStore:
    """Clicked keypoints of one sequence.

    Parameters
    ----------
    cameras : list of str, (C,) camera names (``Cam1`` ...)
    birds : list of str, (B,) bird IDs
    keypoints : list of str, (K,) keypoint names (``hd_beak`` ...), annotation order
    """

    changed = Signal(int, int)  # camera index, video frame

    def __init__(self, cameras, birds, keypoints):
        self.cameras, self.birds, self.keypoints = list(cameras), list(birds), list(keypoints)
        self._xy: dict[int, np.ndarray] = {}  # frame -> (C, B, K, 2) px
        self._st: dict[int, np.ndarray] = {}  # frame -> (C, B, K) int8 state

    # ----- indices -----------------------------------------------------------
    def _index(self, kind: str, names: list, value) -> int:
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            if 0 <= value < len(names):
                return int(value)
            raise Pop3dError(f"{kind} index {value} out of range (0..{len(names) - 1})")
        try:
            return names.index(value)
        except ValueError:
            raise Pop3dError(f"unknown {kind} {value!r}; known: {', '.join(map(str, names))}") from None

    def index(self, cam, bird, keypoint) -> tuple[int, int, int]:
        """Indices of a camera, bird and keypoint given by name or index (Pop3dError if unknown)."""
        return (self._index("camera", self.cameras, cam), self._index("bird", self.birds, bird),
                self._index("keypoint", self.keypoints, keypoint))

    def _frame(self, frame: int, create: bool):
        frame = int(frame)
        if frame < 0:
            raise Pop3dError(f"video frame {frame} is negative")
        if frame not in self._xy and create:
            C, B, K = len(self.cameras), len(self.birds), len(self.keypoints)
            self._xy[frame] = np.full((C, B, K, 2), np.nan)
            self._st[frame] = np.zeros((C, B, K), np.int8)
        return frame

    # ----- reading -----------------------------------------------------------
    def get(self, cam, frame, bird, keypoint):
        """(x, y) px, :data:`NOT_VISIBLE`, or None when not annotated."""
        c, b, k = self.index(cam, bird, keypoint)
        frame = int(frame)
        if frame not in self._st:
            return None
        st = self._st[frame][c, b, k]
        if st == _CLICKED:
            return tuple(float(v) for v in self._xy[frame][c, b, k])
        return NOT_VISIBLE if st == _HIDDEN else None

    def frames(self) -> list[int]:
        """Video frames with at least one entry, sorted."""
        return sorted(f for f, st in self._st.items() if st.any())

    def __len__(self) -> int:
        return int(sum((st != _EMPTY).sum() for st in self._st.values()))

    def arrays(self, frames=None):
        """Clicks as arrays.

        Returns
        -------
        frames : (Fa,) int64, annotated video frames
        xy : (C, Fa, B, K, 2) float64, px; NaN where not clicked
        state : (C, Fa, B, K) int8, 0 not annotated, 1 clicked, 2 not visible
        """
        frames = self.frames() if frames is None else [int(f) for f in frames]
        C, B, K = len(self.cameras), len(self.birds), len(self.keypoints)
        xy = np.full((C, len(frames), B, K, 2), np.nan)
        st = np.zeros((C, len(frames), B, K), np.int8)
        for i, f in enumerate(frames):
            if f in self._xy:
                xy[:, i] = np.where((self._st[f] == _CLICKED)[..., None], self._xy[f], np.nan)
                st[:, i] = self._st[f]
        return np.asarray(frames, np.int64), xy, st

    # ----- raw mutation (commands only) ---------------------------------------
    def _put(self, c, frame, b, k, value) -> None:
        frame = self._frame(frame, create=True)
        if value is None:
            self._st[frame][c, b, k] = _EMPTY
            self._xy[frame][c, b, k] = np.nan
        elif isinstance(value, str):
            if value != NOT_VISIBLE:
                raise Pop3dError(f"annotation value must be (x, y), None or {NOT_VISIBLE!r}, got {value!r}")
            self._st[frame][c, b, k] = _HIDDEN
            self._xy[frame][c, b, k] = np.nan
        else:
            x, y = (float(v) for v in value)
            if not (np.isfinite(x) and np.isfinite(y)):
                raise Pop3dError(f"click ({x}, {y}) is not a finite pixel position")
            self._st[frame][c, b, k] = _CLICKED
            self._xy[frame][c, b, k] = (x, y)


class SetPoint:
    """Set one keypoint in one view: (x, y) px, :data:`NOT_VISIBLE`, or None (erase).

    Consecutive ``SetPoint`` commands with the same ``drag`` id on the same entry
    merge into one undo step (a drag).
    """

    def __init__(self, store: AnnotationStore, cam, frame: int, bird, keypoint, value, drag=None):
        self.store = store
        self.c, self.b, self.k = store.index(cam, bird, keypoint)
        self.frame = int(frame)
        self.new = value if value is None or isinstance(value, str) else tuple(float(v) for v in value)
        self.old = store.get(self.c, self.frame, self.b, self.k)
        self.merge_key = None if drag is None else ("SetPoint", drag, self.c, self.frame, self.b, self.k)
        what = "erase" if value is None else ("mark not visible" if isinstance(value, str) else "click")
        self.text = f"{what} {store.keypoints[self.k]} of {store.birds[self.b]} in {store.cameras[self.c]}"

    def redo(self) -> None:
        """Apply the new value."""
        self.store._put(self.c, self.frame, self.b, self.k, self.new)
        self.store.changed.emit(self.c, self.frame)

    def undo(self) -> None:
        """Restore the old value."""
        self.store._put(self.c, self.frame, self.b, self.k, self.old)
        self.store.changed.emit(self.c, self.frame)

    def merge(self, other) -> bool:
        """Absorb a later command of the same drag (keeps the original old value)."""
        if isinstance(other, SetPoint) and other.merge_key == self.merge_key:
            self.new = other.new
            return True
        return False


class SetPoints:
    """Set many entries at once (import, simulated clicks): one undo step.

    Parameters
    ----------
    entries : iterable of (cam, frame, bird, keypoint, value)
    """

    merge_key = None

    def __init__(self, store: AnnotationStore, entries, text: str = "set points"):
        self.store, self.text = store, text
        self.items = []
        for cam, frame, bird, kp, value in entries:
            c, b, k = store.index(cam, bird, kp)
            v = value if value is None or isinstance(value, str) else tuple(float(x) for x in value)
            self.items.append((c, int(frame), b, k, v, store.get(c, int(frame), b, k)))

    def _apply(self, new: bool) -> None:
        touched = set()
        for c, f, b, k, v, old in self.items if new else reversed(self.items):
            self.store._put(c, f, b, k, v if new else old)
            touched.add((c, f))
        for c, f in sorted(touched):
            self.store.changed.emit(c, f)

    def redo(self) -> None:
        """Apply all entries."""
        self._apply(True)

    def undo(self) -> None:
        """Restore all entries."""
        self._apply(False)


class ClearPoints(SetPoints):
    """Erase every keypoint of one bird (or all birds) in one view and frame (the reference 'r' key)."""

    def __init__(self, store: AnnotationStore, cam, frame: int, bird=None):
        c = store.index(cam, 0, 0)[0]
        birds = range(len(store.birds)) if bird is None else [store.index(cam, bird, 0)[1]]
        entries = [(c, frame, b, k, None) for b in birds for k in range(len(store.keypoints))]
        super().__init__(store, entries, text=f"clear {store.cameras[c]} frame {frame}")


# ----- native format ---------------------------------------------------------
_FIELDS = ["camera", "frame", "bird", "keypoint", "x", "y", "state"]


def write_annotations(path: str | Path, store: AnnotationStore) -> Path:
    """Write every entry of ``store`` to the native CSV, atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_FIELDS)
    for f in store.frames():
        st, xy = store._st[f], store._xy[f]
        for c, b, k in zip(*np.nonzero(st)):
            if st[c, b, k] == _CLICKED:
                w.writerow([store.cameras[c], f, store.birds[b], store.keypoints[k],
                            repr(float(xy[c, b, k, 0])), repr(float(xy[c, b, k, 1])), "clicked"])
            else:
                w.writerow([store.cameras[c], f, store.birds[b], store.keypoints[k], "", "", NOT_VISIBLE])
    return write_text(path, buf.getvalue())


def read_annotations(path: str | Path, store: AnnotationStore) -> SetPoints:
    """Parse a native annotation CSV into a :class:`SetPoints` command for ``store``.

    Push the result on a History to apply it (undoable). Unknown cameras, birds
    or keypoints raise :class:`FormatError` naming the file and line.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "annotation file not found")
    rows = list(csv.reader(path.read_text().splitlines()))
    if not rows or rows[0] != _FIELDS:
        raise FormatError(path, f"header must be {','.join(_FIELDS)}", line=1)
    entries = []
    for i, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(_FIELDS):
            raise FormatError(path, f"expected {len(_FIELDS)} fields, got {len(row)}", line=i)
        cam, frame, bird, kp, x, y, state = row
        try:
            store.index(cam, bird, kp)
            frame = int(frame)
            value = NOT_VISIBLE if state == NOT_VISIBLE else (float(x), float(y))
            if state not in ("clicked", NOT_VISIBLE):
                raise Pop3dError(f"state must be 'clicked' or {NOT_VISIBLE!r}, got {state!r}")
        except (Pop3dError, ValueError) as exc:
            raise FormatError(path, str(exc), line=i) from None
        entries.append((cam, frame, bird, kp, value))
    return SetPoints(store, entries, text=f"load {path.name}")


# ----- reference format --------------------------------------------------------
def read_reference_csv(path: str | Path, store: AnnotationStore, cam) -> SetPoints:
    """Parse a reference ``CamN_T.csv`` into a :class:`SetPoints` command (0, 0 = not annotated).

    Columns must be ``frame`` then ``<bird>_<keypoint>_x/_y`` pairs of known birds
    and keypoints; anything else raises :class:`FormatError` naming the column.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "annotation file not found")
    rows = list(csv.reader(path.read_text().splitlines()))
    if not rows or rows[0][:1] != ["frame"]:
        raise FormatError(path, "first column must be 'frame'", line=1)
    names = {f"{b}_{k}": (b, k) for b in store.birds for k in store.keypoints}
    cols = []
    for j, name in enumerate(rows[0][1:], start=2):
        base, _, coord = name.rpartition("_")
        if base not in names or coord not in ("x", "y"):
            raise FormatError(path, "not <bird>_<keypoint>_x/_y of a known bird and keypoint "
                              f"(birds {store.birds})", line=1, column=name)
        cols.append((j - 1, names[base], coord))
    entries = []
    for i, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            vals = [float(v) if v.strip() else 0.0 for v in row]
        except ValueError:
            raise FormatError(path, "non-numeric value", line=i) from None
        if len(vals) != len(rows[0]):
            raise FormatError(path, f"expected {len(rows[0])} fields, got {len(vals)}", line=i)
        frame = int(vals[0])
        pts: dict = {}
        for j, (b, k), coord in cols:
            pts.setdefault((b, k), {})[coord] = vals[j]
        for (b, k), p in pts.items():
            x, y = p.get("x", 0.0), p.get("y", 0.0)
            if (x, y) != (0.0, 0.0) and np.isfinite(x) and np.isfinite(y):
                entries.append((cam, frame, b, k, (x, y)))
    return SetPoints(store, entries, text=f"load {path.name}")


def write_reference_csv(path: str | Path, store: AnnotationStore, cam) -> Path:
    """Write one camera's clicks as a reference ``CamN_T.csv`` (0 = not annotated / not visible)."""
    c = store.index(cam, 0, 0)[0]
    frames, xy, _ = store.arrays()
    header = ["frame"] + [f"{b}_{k}_{a}" for b in store.birds for k in store.keypoints for a in "xy"]
    lines = [",".join(header)]
    for i, f in enumerate(frames):
        v = np.nan_to_num(xy[c, i].reshape(-1), nan=0.0)
        lines.append(",".join([str(int(f))] + [("%.3f" % x).rstrip("0").rstrip(".") for x in v]))
    return write_text(path, "\n".join(lines) + "\n")
