"""Timeline lanes of a session: flags, gaps, annotated frames and verdicts per bird.

GUI-free: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Lanes", "VERDICT_CODES", "session_lanes", "body_gaps"]

#: codes of :attr:`Session.verdict_kinds` (0 = no verdict)
VERDICT_CODES = {"accept": 1, "reject": 2, "fix": 3}


@dataclass(frozen=True)
class Lanes:
    """Timeline lanes: boolean event masks over the frames.

    Attributes
    ----------
    names : tuple of str
        (L,) lane labels, e.g. ``"452_0107 flags"``.
    bird : (L,) int64
        Bird index of each lane.
    kind : tuple of str
        (L,) ``"flags"``, ``"flags:<reason>"``, ``"gaps"``, ``"annotated"`` or ``"verdicts"``.
    masks : (L, F) bool
        True where the lane has an event at that frame.
    codes : (L, F) uint8 or None
        What the event is where a lane tells events apart: for ``"verdicts"`` lanes the
        :data:`VERDICT_CODES` (1 accept, 2 reject, 3 fix); 0 elsewhere. None: events are alike.
    """

    names: tuple[str, ...]
    bird: np.ndarray
    kind: tuple[str, ...]
    masks: np.ndarray = field(repr=False)
    codes: np.ndarray | None = field(default=None, repr=False)


def session_lanes(session, expanded: bool = False) -> Lanes:
    """Timeline lanes of a :class:`~pop3d.state.session.Session`, grouped per bird.

    Parameters
    ----------
    session : Session
    expanded : bool
        One flag lane per reason (True) or one lane for all flags (False).
    """
    f = session.n_frames
    reasons = session.flags.reasons if expanded else ()
    gaps = session.gaps().any(axis=-1)
    names, birds, kinds, masks = [], [], [], []
    fl = session.flags
    ok = (fl.frame >= 0) & (fl.frame < f)
    for b, bird in enumerate(session.birds):
        sel = ok & (fl.bird == b)
        groups = [(f"flags:{r}", sel & (fl.reason == r)) for r in reasons] or [("flags", sel)]
        for kind, rows in groups:
            m = np.zeros(f, bool)
            m[fl.frame[rows]] = True
            masks.append(m)
            kinds.append(kind)
            birds.append(b)
            names.append(f"{bird} {kind.replace('flags:', '')}")
        for kind, m in (("gaps", gaps[:, b]), ("annotated", session.annotated[:, b]),
                        ("verdicts", session.verdicts[:, b])):
            masks.append(m)
            kinds.append(kind)
            birds.append(b)
            names.append(f"{bird} {kind}")
    arr = np.array(masks, bool).reshape(len(masks), f) if masks else np.zeros((0, f), bool)
    codes = np.zeros(arr.shape, np.uint8)
    vl = np.array([k == "verdicts" for k in kinds], bool)
    if vl.any():
        codes[vl] = np.where(session.verdicts.T, session.verdict_kinds.T, 0)
    return Lanes(tuple(names), np.array(birds, np.int64), tuple(kinds), arr, codes)


def body_gaps(points3d, species) -> np.ndarray:
    """(F, B, NB) bool: True where a rigid body has no pose (all its points NaN in ``points3d`` (F, B, P, 3))."""
    nb = len(species.bodies)
    finite = np.isfinite(points3d).all(axis=-1)  # (F, B, P)
    out = np.empty(finite.shape[:2] + (nb,), bool)
    for bi in range(nb):
        out[:, :, bi] = ~finite[:, :, species.point_body == bi].any(axis=-1)
    return out
