"""FlagReview: the review keys of the annotation tools, from one flag to the next unreviewed one.

* A / R / X give the current flag (:class:`pop3d.state.flag_cursor.FlagCursor`:
  the playhead's frame and the selected bird) its verdict through the review
  list (:meth:`app.review_panel.ReviewPanel.give_verdict`: undoable, written at
  once; *fix* needs clicks in two views), then move on to the next flag without
  a verdict (after the end: the first one before).
* U goes to the next unreviewed flag.
* :meth:`FlagReview.verdict_kinds` gives the timeline's verdict lane which verdict
  each frame has (accept, reject, fix; several in one frame show the most serious).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pop3d.state.session import VERDICT_CODES

if TYPE_CHECKING:
    from pop3d.state.flag_cursor import FlagCursor

    from .annotation_tools import AnnotationTools


__all__ = ["FlagReview"]

_RANK = {1: 0, 3: 1, 2: 2}  # VERDICT_CODES by seriousness: accept < fix < reject


class FlagReview:
    """Verdict and navigation keys over the QA flags.

    Parameters
    ----------
    tools : app.annotation_tools.AnnotationTools
        Gives the document (verdicts), the review panel and the window (its transport's
        flag cursor and status bar).
    """

    def __init__(self, tools: AnnotationTools) -> None:
        self.tools = tools
        # the review list (and its full-resolution crops) follows the flag keys
        self.cursor.moved.connect(self._follow)

    def _follow(self, row: int) -> None:
        rp = self.tools.review_panel
        if np.flatnonzero(rp.rows == row).size:
            self._select(row)

    @property
    def cursor(self) -> FlagCursor:
        """The window's :class:`~pop3d.state.flag_cursor.FlagCursor`."""
        return self.tools.window.transport.flags

    def verdict_of(self, row: int) -> str | None:
        """The verdict given to flag ``row`` of ``session.flags`` (None: not reviewed, or a whole-frame flag)."""
        frame, bird, part = self.cursor.key(row)
        if not bird:  # a flag of the whole frame: verdicts are given per bird
            return None
        got = self.tools.doc.verdicts.get(frame, bird, part)
        return None if got is None else got[0]

    def reviewed(self, row: int) -> bool:
        """True when flag ``row`` has a verdict."""
        return self.verdict_of(row) is not None

    def act(self, action: str) -> bool:
        """``accept`` / ``reject`` / ``fix`` the current flag, then go to the next unreviewed one;
        or ``next_unreviewed``. False (the status bar says why) when nothing was done."""
        bar = self.tools.window.statusBar()
        if action != "next_unreviewed":
            row = self.cursor.current()
            if row is None:
                bar.showMessage("no flag at this frame: PgDown goes to the next one", 5000)
                return False
            rp = self.tools.review_panel
            if not self.cursor.key(row)[1]:
                bar.showMessage("a flag of the whole frame: select a bird's flag for a verdict", 8000)
                return False
            if not self._select(row) or not rp.give_verdict(action):
                bar.showMessage(rp.message.text() or "no verdict given", 8000)
                return False
        nxt = self.tools.window.transport.jump_flag(1, skip=self.reviewed)
        if nxt is None:
            nxt = self.cursor.go(self.cursor.step(-1, skip=self.reviewed))
        if nxt is None:
            bar.showMessage("every flag has a verdict", 8000)
            return action != "next_unreviewed"
        self._select(nxt)
        return True

    def _select(self, row: int) -> bool:
        """Select flag ``row`` in the review list (where verdicts are given); False when filtered out."""
        rp = self.tools.review_panel
        where = np.flatnonzero(rp.rows == row)
        if where.size == 0:
            rp.message.setText("this flag is hidden by the review list's filters")
            return False
        if rp.table.currentRow() != int(where[0]):
            rp.select_row(int(where[0]))
        return True

    def verdict_kinds(self) -> np.ndarray:
        """(F, B) uint8 :data:`~pop3d.state.session.VERDICT_CODES` per frame and bird (0: none)."""
        s = self.tools.session
        kinds = np.zeros((s.n_frames, len(s.birds)), np.uint8)
        for frame, bird, _part, verdict, _note in self.tools.doc.verdicts.rows():
            code = VERDICT_CODES.get(verdict, 0)
            if code and 0 <= frame < s.n_frames and bird in s.birds:
                b = s.birds.index(bird)
                old = int(kinds[frame, b])
                if not old or _RANK[code] > _RANK[old]:
                    kinds[frame, b] = code
        return kinds
