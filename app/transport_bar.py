"""TransportBar: play/pause, speed, loop range, steps, flag jumps, go-to-frame, slider.

Every control writes the frame through the session's Playhead and follows it
back, so spin box, slider and the other views never disagree. The keyboard
shortcuts live in :attr:`TransportBar.actions` (``QAction`` objects the main
window adds to itself so they work everywhere) and are listed by
:meth:`shortcut_table` for the help dialog.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from PySide6 import QtCore, QtGui, QtWidgets

from pop3d.state.flag_cursor import FlagCursor

if TYPE_CHECKING:
    from pop3d.state.session import Session

__all__ = ["TransportBar", "SPEEDS"]

#: playback speed factors offered
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)


class TransportBar(QtWidgets.QWidget):
    """Playback and navigation controls bound to ``session.playhead``.

    Parameters
    ----------
    session : Session
    parent : QWidget, optional

    Attributes
    ----------
    playing : bool
    speed : float
        Playback speed factor (1 = the video's frame rate).
    loop : bool
        Loop inside ``playhead.loop_range`` while playing.
    actions : dict of str -> QAction
    flags : pop3d.state.flag_cursor.FlagCursor
        The current QA flag; PgDown / PgUp walk it (selecting each flag's bird).
    """

    playing_changed = QtCore.Signal(bool)

    def __init__(self, session: Session, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.session = session
        self.ph = session.playhead
        self.speed = 1.0
        self.loop = False
        self.flags = FlagCursor(session)
        self._t0, self._played = 0.0, 0
        self._timer = QtCore.QTimer(self)
        self._timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
        self._timer.timeout.connect(self._tick)
        self.actions: dict[str, QtGui.QAction] = {}
        self._build()
        self.ph.frame_changed.connect(self._on_frame_changed)
        self.ph.loop_changed.connect(self._on_loop_changed)
        self._on_frame_changed(self.ph.frame)

    # ------------------------------------------------------------ public
    @property
    def playing(self) -> bool:
        """Whether playback runs."""
        return self._timer.isActive()

    def play(self, on: bool = True) -> None:
        """Start or stop playback."""
        if on == self.playing:
            return
        if on:
            self._clock_start()
            self._timer.start(self._interval_ms())
        else:
            self._timer.stop()
        self._play_btn.setText("Pause" if on else "Play")
        self.playing_changed.emit(on)

    def toggle_play(self) -> None:
        """Play if paused, pause if playing."""
        self.play(not self.playing)

    def set_speed(self, speed: float) -> None:
        """Set the playback speed factor."""
        self.speed = float(speed)
        self._clock_start()
        i = self._speed.findData(self.speed)
        if i >= 0 and i != self._speed.currentIndex():
            self._speed.setCurrentIndex(i)
        if self.playing:
            self._timer.setInterval(self._interval_ms())

    def jump_flag(self, direction: int, skip: Callable[[int], bool] | None = None) -> int | None:
        """Go to the next (+1) or previous (-1) flag and select its bird; returns its row (None: no more).

        Several flags of one frame are visited one by one. ``skip(row)`` leaves rows out.
        """
        return self.flags.go(self.flags.step(direction, skip))

    def go_to_dialog(self) -> None:
        """Ask for a frame number and go there."""
        n, ok = QtWidgets.QInputDialog.getInt(self, "Go to frame", "Frame:", self.ph.frame, 0,
                                              self.ph.n_frames - 1)
        if ok:
            self.ph.frame = n

    def shown_frames(self) -> tuple[int, int]:
        """The frames the spin box and the slider show (they follow the Playhead)."""
        return self._spin.value(), self._slider.value()

    def shortcut_table(self) -> list[tuple[str, str]]:
        """(keys, what it does) for every shortcut, for the help dialog."""
        return [(", ".join(s.toString() for s in a.shortcuts()), a.text().replace("&", ""))
                for a in self.actions.values()]

    # ---------------------------------------------------------- building
    def _build(self) -> None:
        lay = QtWidgets.QHBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        for name, text, keys, handler, label in self._action_spec():
            act = QtGui.QAction(text, self)
            act.setShortcuts([QtGui.QKeySequence(k) for k in keys])
            act.setShortcutContext(QtCore.Qt.ShortcutContext.WindowShortcut)
            act.triggered.connect(lambda _=False, h=handler: h())
            self.actions[name] = act
            if label:
                btn = QtWidgets.QToolButton(self)
                btn.setText(label)
                btn.setToolTip(f"{text} ({', '.join(keys)})")
                btn.clicked.connect(lambda _=False, h=handler: h())
                btn.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
                lay.addWidget(btn)
                if name == "play":
                    self._play_btn = btn
        self._build_frame_fields(lay)
        self._build_speed_and_loop(lay)
        self._on_loop_changed(*self.ph.loop_range)

    def _action_spec(self) -> list:
        """(name, text, shortcuts, handler, button label or None) of every transport action, in button order."""
        ph = self.ph
        return [
            ("play", "Play / pause", ["Space"], self.toggle_play, "Play"),
            ("back10", "Step back 10 frames", ["Shift+Left"], lambda: ph.step(-10), "-10"),
            ("back1", "Step back 1 frame", ["Left", ","], lambda: ph.step(-1), "-1"),
            ("fwd1", "Step forward 1 frame", ["Right", "."], lambda: ph.step(1), "+1"),
            ("fwd10", "Step forward 10 frames", ["Shift+Right"], lambda: ph.step(10), "+10"),
            ("prevflag", "Previous flagged frame", ["PgUp", "Shift+F"], lambda: self.jump_flag(-1), "< flag"),
            ("nextflag", "Next flagged frame", ["PgDown", "F"], lambda: self.jump_flag(1), "flag >"),
            ("first", "First frame", ["Home"], lambda: setattr(ph, "frame", 0), None),
            ("last", "Last frame", ["End"], lambda: setattr(ph, "frame", ph.n_frames - 1), None),
            ("goto", "Go to frame...", ["Ctrl+G"], self.go_to_dialog, None),
            ("loopin", "Set loop start here", ["["], lambda: self._set_loop(ph.frame, None), None),
            ("loopout", "Set loop end here", ["]"], lambda: self._set_loop(None, ph.frame), None),
            ("loop", "Loop on / off", ["L"], lambda: self._loop_box.toggle(), None),
            ("faster", "Faster", ["+", "="], lambda: self._speed_step(1), None),
            ("slower", "Slower", ["-"], lambda: self._speed_step(-1), None),
        ]

    def _build_frame_fields(self, lay: QtWidgets.QHBoxLayout) -> None:
        """The frame slider, the frame spin box and the last frame's number."""
        ph = self.ph
        self._slider = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal, self)
        self._slider.setRange(0, ph.n_frames - 1)
        self._slider.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        self._slider.valueChanged.connect(lambda v: setattr(ph, "frame", v))
        lay.addWidget(self._slider, 1)
        self._spin = QtWidgets.QSpinBox(self)
        self._spin.setRange(0, ph.n_frames - 1)
        self._spin.setKeyboardTracking(False)
        self._spin.valueChanged.connect(lambda v: setattr(ph, "frame", v))
        self._spin.setToolTip("Current frame (Ctrl+G: go to frame)")
        lay.addWidget(self._spin)
        self._total = QtWidgets.QLabel(f"/ {ph.n_frames - 1}", self)
        lay.addWidget(self._total)

    def _build_speed_and_loop(self, lay: QtWidgets.QHBoxLayout) -> None:
        """The speed box, the loop check box and the loop range's label."""
        self._speed = QtWidgets.QComboBox(self)
        for s in SPEEDS:
            self._speed.addItem(f"{s:g}x", s)
        self._speed.setCurrentIndex(SPEEDS.index(1.0))
        self._speed.currentIndexChanged.connect(lambda i: self.set_speed(self._speed.itemData(i)))
        self._speed.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        lay.addWidget(self._speed)
        self._loop_box = QtWidgets.QCheckBox("loop", self)
        self._loop_box.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        self._loop_box.toggled.connect(lambda on: setattr(self, "loop", on))
        lay.addWidget(self._loop_box)
        self._loop_label = QtWidgets.QLabel(self)
        lay.addWidget(self._loop_label)

    # ---------------------------------------------------------- handlers
    def _interval_ms(self) -> int:
        return max(1, int(round(1000.0 / (self.session.fps * self.speed))))

    def _clock_start(self) -> None:
        self._t0, self._played = time.perf_counter(), 0

    def _tick(self) -> None:
        """Advance to where the wall clock says playback should be (frames are dropped,
        not slowed down, when drawing cannot keep up)."""
        due = int((time.perf_counter() - self._t0) * self.session.fps * self.speed)
        if due <= self._played:
            return
        before = self.ph.frame
        self.ph.step(due - self._played, loop=self.loop)
        self._played = due
        if self.ph.frame == before and not self.loop:  # reached the end
            self.play(False)

    def _set_loop(self, start, stop) -> None:
        a, b = self.ph.loop_range
        self.ph.loop_range = (a if start is None else start, b if stop is None else stop)

    def _speed_step(self, delta: int) -> None:
        i = min(max(SPEEDS.index(self.speed) + delta if self.speed in SPEEDS else 2, 0), len(SPEEDS) - 1)
        self.set_speed(SPEEDS[i])

    def _on_frame_changed(self, frame: int) -> None:
        for w in (self._slider, self._spin):
            if w.value() != frame:
                w.setValue(frame)  # its valueChanged writes the same frame back: a no-op

    def _on_loop_changed(self, start: int, stop: int) -> None:
        self._loop_label.setText(f"[{start}, {stop}]")

    def detach(self) -> None:
        """Stop playback and disconnect from the Playhead."""
        self.play(False)
        self.ph.frame_changed.disconnect(self._on_frame_changed)
        self.ph.loop_changed.disconnect(self._on_loop_changed)
