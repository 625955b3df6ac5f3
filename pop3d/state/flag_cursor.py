"""Walking the QA flags one at a time: the current flag, next / previous, next unreviewed, and what it is about.

A flag is a (video frame, bird, body part) of :class:`~pop3d.workspace.flags.Flags`
with every reason and score given for it (one row each in ``QA/flags.csv``; a
verdict is given to the whole). :class:`FlagCursor` orders the flags by (frame,
bird, body part), names each by its first row, and derives the *current* flag from the session itself, the playhead's
frame and the selected bird, so a flag chosen anywhere (the review list, the
timeline, a key) is the current one everywhere. Moving to a flag sets the frame
and selects its bird.

What a flag is about (:meth:`FlagCursor.describe`): the bird, the reason, the
score, the keypoints of the flagged body part (every keypoint for a whole-bird
flag) and the views that see them at that frame, with the detector's distance in
pixels per view when predictions are loaded.

GUI-free: numpy only; the app's flag strip draws it and dispatches its keys here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from psygnal import Signal

__all__ = ["flag_centres", "FlagCursor", "FlagInfo"]


@dataclass(frozen=True)
class FlagInfo:
    """One flag as a reviewer reads it.

    Attributes
    ----------
    row : int
        Index into ``session.flags``.
    position : int
        0-based place in the cursor's order; ``count`` flags in all.
    count : int
    frame : int
        Video frame.
    bird : str
        Bird ID ("" for a flag of the whole frame).
    part : str
        Body prefix, or "" for the whole bird.
    reason : str
        Every reason given for this frame, bird and part, comma separated.
    score : float
        The first reason's score; NaN when it has none.
    scores : tuple of float
        One per reason.
    keypoints : tuple of str
        Keypoints of the flagged part.
    views : tuple of str
        Cameras whose image contains at least one of those keypoints at ``frame``,
        each with the detector's median distance, e.g. ``"Cam2 (14.2 px)"``, when known.
    """

    row: int
    position: int
    count: int
    frame: int
    bird: str
    part: str
    reason: str
    score: float
    scores: tuple[float, ...]
    keypoints: tuple[str, ...]
    views: tuple[str, ...]


class FlagCursor:
    """The current QA flag of a :class:`~pop3d.state.session.Session` and moves between flags.

    Parameters
    ----------
    session : Session
        Its ``flags``, ``playhead`` and ``selected_bird`` are read at each call, so new
        flags (a QA run, a reload) need no notification.

    Signals
    -------
    moved(int)
        :meth:`go` made this row the current flag (also when frame and bird stay the same).
    """

    moved = Signal(int)

    def __init__(self, session) -> None:
        self.session = session
        self._last: int | None = None  # the row moved to last: tells apart flags of one frame and bird

    # ------------------------------------------------------------ order
    def order(self) -> np.ndarray:
        """(N,) int64 the first row of each (frame, bird, body part), sorted by them (the walking order)."""
        fl = self.session.flags
        if not len(fl):
            return np.zeros(0, np.int64)
        rows = np.lexsort((np.arange(len(fl)), fl.body, fl.bird, fl.frame))
        key = np.stack([fl.frame[rows], fl.bird[rows], fl.body[rows]], axis=1)
        first = np.ones(len(rows), bool)
        first[1:] = (key[1:] != key[:-1]).any(axis=1)
        return rows[first].astype(np.int64)

    def rows_of(self, row: int) -> np.ndarray:
        """(n,) int64 every row with the frame, bird and body part of ``row`` (its reasons), file order."""
        fl = self.session.flags
        return np.flatnonzero((fl.frame == fl.frame[row]) & (fl.bird == fl.bird[row]) & (fl.body == fl.body[row]))

    def current(self) -> int | None:
        """The flag row at the current frame for the selected bird (the first of several), or None.

        With no bird selected, or none of its flags at this frame, the first flag of the frame.
        """
        s = self.session
        order = self.order()
        here = order[s.flags.frame[order] == s.playhead.frame]
        if here.size == 0:
            return None
        last = self._last
        if last is not None and last in here and (s.selected_bird is None or s.flags.bird[last] == s.selected_bird):
            return int(last)
        mine = here[s.flags.bird[here] == s.selected_bird] if s.selected_bird is not None else here[:0]
        return int(mine[0] if mine.size else here[0])

    def step(self, direction: int, skip=None) -> int | None:
        """The next (+1) or previous (-1) flag row after the current position, or None at the end.

        ``skip(row) -> bool`` leaves rows out (e.g. those already reviewed). The position is
        the current flag when there is one, else the current frame.
        """
        order = self.order()
        if order.size == 0:
            return None
        pos = self._position(order)
        idx = np.arange(order.size)
        if direction > 0:
            after = idx[idx > pos] if isinstance(pos, int) else idx[self._frames(order) > pos]
        else:
            after = idx[idx < pos][::-1] if isinstance(pos, int) else idx[self._frames(order) < pos][::-1]
        for i in after:
            if skip is None or not skip(int(order[i])):
                return int(order[i])
        return None

    def go(self, row: int | None) -> int | None:
        """Make ``row`` the current flag: select its bird, then move the playhead to its frame."""
        if row is None:
            return None
        s = self.session
        self._last = int(row)
        bird = int(s.flags.bird[row])
        if bird >= 0:
            s.select_bird(bird)
        s.playhead.frame = int(s.flags.frame[row])
        self.moved.emit(int(row))
        return row

    def key(self, row: int) -> tuple[int, str, str]:
        """(frame, bird name, body prefix or "") of a flag row: the key verdicts are stored under."""
        s = self.session
        b = int(s.flags.bird[row])
        return int(s.flags.frame[row]), (s.birds[b] if b >= 0 else ""), self._part(row)

    # ------------------------------------------------------------ description
    def describe(self, row: int) -> FlagInfo:
        """What flag ``row`` is about (see :class:`FlagInfo`)."""
        s, fl = self.session, self.session.flags
        order = self.order()
        frame, bird, part = self.key(row)
        names = [k.name for k in s.species.keypoints if not part or k.body == part]
        same = self.rows_of(row)
        first = int(same[0])
        pos = np.flatnonzero(order == first)
        return FlagInfo(row=first, position=int(pos[0]) if pos.size else -1, count=int(order.size),
                        frame=frame, bird=bird, part=part, reason=", ".join(str(fl.reason[r]) for r in same),
                        score=float(fl.score[first]), scores=tuple(float(fl.score[r]) for r in same),
                        keypoints=tuple(names), views=self._views(frame, int(fl.bird[row]), names))

    def _views(self, frame: int, bird: int, names) -> tuple[str, ...]:
        """Cameras whose image holds the keypoints ``names`` of ``bird`` at ``frame`` (with the detector's px)."""
        s = self.session
        if bird < 0 or not 0 <= frame < s.n_frames:
            return ()
        kp_names = list(s.species.keypoint_names)
        k_idx = np.array([kp_names.index(n) for n in names], np.intp)
        p_idx = np.asarray(s.species.keypoint_point_index, np.intp)[k_idx]
        out = []
        for c, cam in enumerate(s.cameras):
            xy = s.points2d[c, frame, bird, p_idx]  # (K', 2) px
            w, h = cam.size
            inside = np.isfinite(xy).all(-1) & (xy[:, 0] >= 0) & (xy[:, 1] >= 0) & (xy[:, 0] < w) & (xy[:, 1] < h)
            if not inside.any():
                continue
            name = cam.name or f"camera {c + 1}"
            dist = self._detector_px(c, frame, bird, k_idx, xy)
            out.append(name if dist is None else f"{name} ({dist:.1f} px)")
        return tuple(out)

    def _detector_px(self, c: int, frame: int, bird: int, k_idx, xy) -> float | None:
        pred = self.session.predictions
        if pred is None or frame >= pred.shape[1]:
            return None
        d = np.linalg.norm(pred[c, frame, bird, k_idx] - xy, axis=-1)
        d = d[np.isfinite(d)]
        return float(np.median(d)) if d.size else None

    # ------------------------------------------------------------ helpers
    def _part(self, row: int) -> str:
        body = int(self.session.flags.body[row])
        return "" if body < 0 else self.session.species.bodies[body].prefix

    def _frames(self, order) -> np.ndarray:
        return self.session.flags.frame[order]

    def _position(self, order):
        """Index into ``order`` of the current flag (int), or the current frame as a float when none."""
        cur = self.current()
        if cur is not None:
            return int(np.flatnonzero(order == cur)[0])
        return float(self.session.playhead.frame)


def flag_centres(session, frame: int) -> np.ndarray:
    """(N, 3) world mm: the centre of each flagged bird (or body) at ``frame``, from its finite points."""
    fl = session.flags
    out = []
    for r in np.flatnonzero(fl.frame == frame):
        b, body = int(fl.bird[r]), int(fl.body[r])
        sel = session.species.point_body == body if body >= 0 else slice(None)
        pts = session.points3d[frame, b][sel]
        pts = pts[np.isfinite(pts).all(1)]
        if len(pts):
            out.append(pts.mean(0))
    return np.array(out, float).reshape(-1, 3)
