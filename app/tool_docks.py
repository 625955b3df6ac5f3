"""The tool docks (Annotate, Review): made to scroll rather than squeeze the videos, opened and raised by key."""

from __future__ import annotations

from PySide6 import QtWidgets

__all__ = ["make_dock", "toggle_dock", "first_width"]


def make_dock(window, title: str, widget, area) -> QtWidgets.QDockWidget:
    """A dock ``title`` holding ``widget`` in a scroll area (a narrow dock scrolls its panel), added to ``window``."""
    dock = QtWidgets.QDockWidget(title, window)
    dock.setObjectName(f"dock_{title.lower()}")  # saveState / restoreState know it by this name
    scroll = QtWidgets.QScrollArea(dock)
    scroll.setWidgetResizable(True)
    scroll.setFrameShape(QtWidgets.QFrame.Shape.NoFrame)
    scroll.setWidget(widget)
    scroll.setMinimumWidth(280)
    dock.setWidget(scroll)
    window.addDockWidget(area, dock)
    return dock


def toggle_dock(dock) -> bool:
    """Open ``dock`` (True: it was closed); bring it to the front when open behind another; close it when in front."""
    if not dock.toggleViewAction().isChecked():
        dock.show()
        dock.raise_()
        return True
    if not dock.isVisible() or dock.visibleRegion().isEmpty():
        dock.raise_()
    else:
        dock.hide()
    return False


def first_width(window_width: int) -> int:
    """Width of a dock opened the first time: 2/9 of the window (300-420 px), the rest for the videos."""
    return min(max(int(window_width) * 2 // 9, 300), 420)
