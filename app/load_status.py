"""LoadStatus: the status-bar progress of the background table load, with Cancel.

Shown while :attr:`pop3d.state.session.Session.loader` reads the sequence's tables
(the window already shows the first frames); it draws the session's
:class:`~pop3d.state.table_loader.LoadState` and asks the session to cancel.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

__all__ = ["LoadStatus", "LAND_INTERVAL_MS"]

#: how often the tables the background loader has read are laid in (ms, on the GUI thread)
LAND_INTERVAL_MS = 100


class LoadStatus(QtWidgets.QWidget):
    """A label, a progress bar (tables landed of all) and a Cancel button.

    Parameters
    ----------
    session : Session
        Its ``cancel_loading`` is called on Cancel.

    Signals
    -------
    cancel_requested()
        Cancel was pressed (the session has been asked to stop).
    finished(object)
        The load is over (all landed, cancelled or failed): the final LoadState.
    """

    cancel_requested = QtCore.Signal()
    finished = QtCore.Signal(object)

    @classmethod
    def attach(cls, window) -> LoadStatus:
        """Put one in ``window``'s status bar and lay the session's tables in every
        :data:`LAND_INTERVAL_MS` until the load is over (the window's ``_check_settled`` then runs)."""
        self = cls(window.session, window)
        window.statusBar().addPermanentWidget(self)
        self.finished.connect(lambda _s: window._check_settled())
        self._timer.start()
        self.show_state(window.session.loading)
        if not window.session.loader.started:  # Session.open(..., start_loading=False), as pop3d-app does
            self._grid = window.grid
            window.grid.frame_shown.connect(self._start_after_first_frame)
            QtCore.QTimer.singleShot(0, self._start_after_first_frame)  # frames already shown
        return self

    def _start_after_first_frame(self, *_) -> None:
        """Start the load once every view shows the current frame (so it does not compete with it)."""
        grid = getattr(self, "_grid", None)
        if grid is None or not grid.all_shown(self.session.playhead.frame):
            return
        grid.frame_shown.disconnect(self._start_after_first_frame)
        self._grid = None
        self.session.start_loading()

    def __init__(self, session, parent=None) -> None:
        super().__init__(parent)
        self.session = session
        lay = QtWidgets.QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.label = QtWidgets.QLabel("loading tables...", self)
        self.bar = QtWidgets.QProgressBar(self)
        self.bar.setMaximumWidth(160)
        self.bar.setFormat("%v / %m tables")
        self.cancel_button = QtWidgets.QPushButton("Cancel", self)
        self.cancel_button.setToolTip("Stop loading the tables (those loaded stay shown; the rest stay empty)")
        self.cancel_button.clicked.connect(self._cancel)
        for w in (self.label, self.bar, self.cancel_button):
            lay.addWidget(w)
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(LAND_INTERVAL_MS)
        self._timer.timeout.connect(self.land)
        self._drawn_finished = False

    def loading(self) -> bool:
        """True until this widget has laid in and drawn the load's final state.

        The loader's own state can be finished a moment before the last tables (and a
        damaged file's report) reach the window: what counts is what was laid in and shown.
        """
        return self.session.loading is not None and not self._drawn_finished

    def land(self) -> None:
        """Lay in what has landed (:meth:`Session.land_tables`) and show where the load stands."""
        state = self.session.land_tables()
        self.show_state(state)
        if state is None or state.finished:
            self._drawn_finished = True
            self._timer.stop()
            self.finished.emit(state)

    def stop(self) -> None:
        """The window closes: cancel the load and stop laying tables in."""
        self._timer.stop()
        self._drawn_finished = True  # nothing more is laid in
        if getattr(self, "_grid", None) is not None:
            self._grid.frame_shown.disconnect(self._start_after_first_frame)
            self._grid = None
        self.session.cancel_loading()

    def _cancel(self) -> None:
        self.session.cancel_loading()
        self.cancel_button.setEnabled(False)
        self.label.setText("cancelling: the tables being read finish first...")
        self.cancel_requested.emit()

    def show_state(self, state) -> None:
        """Draw a :class:`~pop3d.state.table_loader.LoadState` (None: hide)."""
        if state is None:
            self.hide()
            return
        self.bar.setRange(0, max(state.total, 1) if state.total or not state.checking else 0)  # 0, 0: busy
        self.bar.setValue(state.done)
        busy = not state.finished
        self.bar.setVisible(busy)
        self.cancel_button.setVisible(busy)
        if state.damaged or state.error:
            text = "; ".join(([state.damaged] if state.damaged else [])
                              + ([f"tables not loaded: {state.error}"] if state.error else []))
            self.label.setText(text)
            self.label.setToolTip(text)
            self.label.setStyleSheet("color: #c0392b")
        elif busy:
            if not state.cancelled:
                self.label.setText("checking the propagated results (CRC-32)" if state.checking
                                   else "loading tables (edits are kept)")
        elif state.cancelled and state.done < state.total:
            self.label.setText(f"table loading cancelled: {state.done} of {state.total} loaded, "
                               "the rest are shown empty")
        else:
            self.label.setText("")
            self.hide()
