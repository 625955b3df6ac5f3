"""ScenePlaceholder: the null 3D panel, shown while the VTK panel loads or when VTK cannot run.

It offers the same methods the main window and the annotation tools call on a
:class:`~app.scene_panel.ScenePanel` (``set_live_points``, ``shows_frame``,
``render_now``, ``finalize``), so no caller checks which panel it has.
"""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtWidgets

__all__ = ["ScenePlaceholder"]


class ScenePlaceholder(QtWidgets.QLabel):
    """A text in place of the 3D panel; keeps the live points it is given (nothing to draw them on).

    Attributes
    ----------
    live_points : (N, 3) float64 world mm, the last points given to :meth:`set_live_points`
    """

    rendered = QtCore.Signal(int)
    paints_outside_qt = False

    def __init__(self, text: str, parent=None) -> None:
        super().__init__(text, parent)
        self.setWordWrap(True)
        self.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        self.live_points = np.zeros((0, 3))

    def set_live_points(self, points, colors) -> None:
        """Keep (N, 3) world mm points (colours unused): there is no 3D view to show them in."""
        self.live_points = np.asarray(points, np.float64).reshape(-1, 3)

    def shows_frame(self, frame: int) -> bool:
        """Always True: a text shows every frame."""
        return True

    def render_now(self) -> None:
        """Nothing to render."""

    def finalize(self) -> None:
        """Nothing to release."""
