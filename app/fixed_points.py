"""The fixes of an edit document laid over the session's propagated points.

A fix (:mod:`pop3d.review.fixes`) replaces a bird's propagated points at one frame by
the triangulation of its clicks. :class:`FixedPoints` keeps the propagated values it
overwrote, so a fix can be re-applied after a change, and everything can go back to
the propagated values (another workspace, or new propagation results). No widgets:
the caller redraws once after a batch (``emit=False`` here).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pop3d.review.fixes import FixStore, apply_fixes

if TYPE_CHECKING:
    from pop3d.state.session import Session

__all__ = ["FixedPoints"]


class FixedPoints:
    """The session's points with the fixes applied, and the propagated values under them.

    Parameters
    ----------
    session : Session
    """

    def __init__(self, session: Session) -> None:
        self.session = session
        self._base: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}  # (frame, bird) -> (P,3), (C,P,2)

    def apply(self, fixes: FixStore, frame: int, bird: int) -> None:
        """Lay ``fixes`` (a fixes store) of bird index ``bird`` at ``frame`` over its propagated points."""
        s = self.session
        if frame >= s.n_frames:
            return
        key = (frame, bird)
        if key not in self._base:
            self._base[key] = (s.points3d[frame, bird].copy(), s.points2d[:, frame, bird].copy())
        base3, base2 = self._base[key]
        p3, p2 = apply_fixes(base3[None, None], base2[:, None, None], s.cameras, s.species.keypoint_point_index,
                             fixes, birds=[s.birds[bird]], frames=[frame])
        s.set_bird_points(frame, bird, p3[0, 0], p2[:, 0, 0], emit=False)  # the caller redraws once

    def apply_all(self, fixes: FixStore) -> None:
        """Lay every row of ``fixes`` over the propagated points."""
        for f, bird, _, _ in fixes.rows():
            self.apply(fixes, f, self.session.birds.index(bird))

    def restore(self) -> None:
        """Put the propagated values back wherever a fix overwrote them."""
        for (f, b), (p3, p2) in list(self._base.items()):
            self.session.set_bird_points(f, b, p3, p2, emit=False)
        self._base.clear()

    def forget(self) -> None:
        """The session's points were reloaded (new propagation): nothing under the fixes is kept."""
        self._base.clear()
