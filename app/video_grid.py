"""VideoGrid: one VideoView per camera in a near-square grid; any view can be maximised."""

from __future__ import annotations

import math

from PySide6 import QtCore, QtWidgets

from .video_view import VideoView

__all__ = ["VideoGrid"]


class VideoGrid(QtWidgets.QWidget):
    """All cameras of a session (2x2 for four, any number works).

    Parameters
    ----------
    session : Session
    sources : list of FrameSource or None
        One per camera (None: that camera has no video).
    parent : QWidget, optional

    Attributes
    ----------
    views : list of VideoView
    maximised : int or None
        Camera shown alone, or None.
    """

    frame_shown = QtCore.Signal(int, int)  # camera, frame

    def __init__(self, session, sources, parent=None) -> None:
        super().__init__(parent)
        self.session = session
        self.maximised: int | None = None
        self._layout = QtWidgets.QGridLayout(self)
        self._layout.setContentsMargins(0, 0, 0, 0)
        self._layout.setSpacing(2)
        self.views = [VideoView(session, c, sources[c] if sources else None, self)
                      for c in range(session.n_cameras)]
        cols = max(1, math.ceil(math.sqrt(len(self.views))))
        for i, v in enumerate(self.views):
            self._layout.addWidget(v, i // cols, i % cols)
            v.maximise_requested.connect(self.toggle_maximise)
            v.shown.connect(self.frame_shown)
            v.shown.connect(self._on_view_shown)
        self.paint_now = True

    def _on_view_shown(self, _camera: int, frame: int) -> None:
        """Once every view holds the current frame, paint them now, in this call.

        Otherwise Qt paints them on a later pass of the event loop, after whatever else was
        queued for the same frame change (the 3D panel's render takes 20-90 ms with software
        GL): the new frame would reach the screen that much later. Costs a second, later
        paint of each view (about 1 ms), so it is skipped during playback.
        """
        if not self.paint_now or frame != self.session.playhead.frame or not self.all_shown(frame):
            return
        if not all(v.paused for v in self.views):  # playing: paint order matters less than CPU
            return
        for v in self.views:
            if v.isVisible():
                v.viewport().repaint()

    def toggle_maximise(self, camera: int) -> None:
        """Show ``camera`` alone, or all cameras again if it already is."""
        self.maximised = None if self.maximised == camera else int(camera)
        for v in self.views:
            v.setVisible(self.maximised is None or v.camera == self.maximised)

    def all_shown(self, frame: int) -> bool:
        """True when every view shows ``frame``."""
        return all(v.shown_frame == frame for v in self.views)

    def set_overlay(self, name: str, visible: bool) -> None:
        """Toggle an overlay in every view."""
        for v in self.views:
            v.set_overlay(name, visible)

    def set_follow(self, follow: bool) -> None:
        """Follow the selected bird in every view."""
        for v in self.views:
            v.set_follow(follow)

    def detach(self) -> None:
        """Disconnect every view from the session."""
        for v in self.views:
            v.detach()
