"""FlagStrip: one line under the videos saying what the current QA flag is about, with the review keys.

For the current flag (:class:`pop3d.state.flag_cursor.FlagCursor`: the playhead's
frame and the selected bird) it shows on two lines the position among all flags,
the frame, the bird (in its identity colour), the body part, the verdict given so
far and the reasons with their scores; then the keypoints and the views that see
them (with the detector's distance when loaded). A narrow window cuts the lines:
the tooltip has all of it. Buttons: previous / next flag (PgUp / PgDown), next unreviewed
flag (U) and the verdicts accept (A), reject (R), fix (X), which move on to the
next unreviewed flag.

The strip draws and dispatches only: a button emits :attr:`FlagStrip.requested`
with its action name; the window and the annotation tools carry it out.
"""

from __future__ import annotations

import html

import numpy as np
from PySide6 import QtCore, QtWidgets

from .colors import bird_color

__all__ = ["FlagStrip", "ACTIONS"]

#: (action, button text, tooltip) of the strip's buttons
ACTIONS = (("previous", "<", "Previous flag (PgUp)"), ("next", ">", "Next flag (PgDown)"),
           ("next_unreviewed", "next unreviewed", "Next flag without a verdict (U)"),
           ("accept", "Accept", "Accept the flagged frame, go to the next unreviewed flag (A)"),
           ("reject", "Reject", "Reject the flagged frame, go to the next unreviewed flag (R)"),
           ("fix", "Fix", "Fix from the clicks in this frame, go to the next unreviewed flag (X)"))


class FlagStrip(QtWidgets.QFrame):
    """The current flag in words, and the review buttons.

    Parameters
    ----------
    session : Session
    cursor : pop3d.state.flag_cursor.FlagCursor
    parent : QWidget, optional

    Attributes
    ----------
    text : str
        What the label shows, as plain text (the tests read it).

    Signals
    -------
    requested(str)
        One of the :data:`ACTIONS` names.
    """

    requested = QtCore.Signal(str)

    def __init__(self, session, cursor, parent=None) -> None:
        super().__init__(parent)
        self.session = session
        self.cursor = cursor
        self.text = ""
        self._verdict_of = lambda row: None  # row -> verdict text or None (set by the annotation tools)
        self.setFrameShape(QtWidgets.QFrame.Shape.StyledPanel)
        lay = QtWidgets.QHBoxLayout(self)
        lay.setContentsMargins(4, 1, 4, 1)
        self.label = QtWidgets.QLabel(self)
        self.label.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.label.setMinimumWidth(50)
        self.label.setSizePolicy(QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Fixed)
        self.label.setFixedHeight(2 * self.label.fontMetrics().lineSpacing() + 4)  # two lines; all of it in the tooltip
        lay.addWidget(self.label, 1)
        self.buttons = {}
        for name, text, tip in ACTIONS:
            b = QtWidgets.QToolButton(self)
            b.setText(text)
            b.setToolTip(tip)
            b.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
            b.clicked.connect(lambda _=False, n=name: self.requested.emit(n))
            lay.addWidget(b)
            self.buttons[name] = b
        session.playhead.frame_changed.connect(self.refresh)
        session.selection_changed.connect(self.refresh)
        session.data_changed.connect(self.refresh)
        cursor.moved.connect(self.refresh)  # another flag of the same frame and bird
        self.refresh()

    def set_verdict_source(self, verdict_of) -> None:
        """``verdict_of(row) -> str or None``: the verdict given to a flag row (the tools' document)."""
        self._verdict_of = verdict_of
        self.refresh()

    def detach(self) -> None:
        """Stop following the session."""
        s = self.session
        s.playhead.frame_changed.disconnect(self.refresh)
        s.selection_changed.disconnect(self.refresh)
        s.data_changed.disconnect(self.refresh)
        self.cursor.moved.disconnect(self.refresh)

    def refresh(self, *_) -> None:
        """Redraw for the current flag."""
        row = self.cursor.current()
        n = len(self.session.flags)
        for name in ("accept", "reject", "fix"):
            self.buttons[name].setEnabled(row is not None)
        if row is None:
            self._show(f"no flag at this frame ({n} flags: PgDown goes to the next, U to the next unreviewed)", "")
            return
        info = self.cursor.describe(row)
        verdict = self._verdict_of(row)
        reasons = ", ".join(f"{r} ({'-' if not np.isfinite(v) else f'{v:.3g}'})"
                            for r, v in zip(info.reason.split(", "), info.scores))
        first = [f"flag {info.position + 1}/{info.count}", f"frame {info.frame}", f"bird {info.bird or '(all)'}",
                 f"part {info.part or 'whole bird'}", f"verdict {verdict or 'none yet'}", f"reason {reasons}"]
        second = [f"keypoints {', '.join(info.keypoints) or '-'}", f"views {', '.join(info.views) or 'none sees it'}"]
        b = int(self.session.flags.bird[row])
        color = "#{:02x}{:02x}{:02x}".format(*bird_color(b)) if b >= 0 else "#dddddd"
        lines = [[html.escape(p) for p in first], [html.escape(p) for p in second]]
        lines[0][2] = f"<b style='color:{color}'>{lines[0][2]}</b>"
        sep = " &nbsp;|&nbsp; "
        self._show("  |  ".join(first) + "\n" + "  |  ".join(second),
                   sep.join(lines[0]) + "<br>" + sep.join(lines[1]))

    def _show(self, plain: str, rich: str) -> None:
        if plain == self.text:  # during playback most frames have no flag: nothing to redo
            return
        self.text = plain
        self.label.setText(rich or html.escape(plain))
        self.label.setToolTip(plain)
