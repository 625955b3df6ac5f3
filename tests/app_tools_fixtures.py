"""Fixtures of the annotation-tool tests (a plugin of tests/conftest.py): the shared window with its annotation tools added, helpers to click like a user."""

from __future__ import annotations

import pytest
from PySide6 import QtCore
from PySide6.QtTest import QTest

__all__ = ["tools", "click_view", "zoom_view", "press_key"]


@pytest.fixture(scope="session")
def tools(app_window, tmp_path_factory):
    """The annotation tools of the shared window, editing into a temporary workspace."""

    p2 = app_window.add_tools(workspace=tmp_path_factory.mktemp("workspace"))
    return p2


def zoom_view(view, center_px, width_px) -> None:
    """Show ``width_px`` image pixels around ``center_px`` (OpenCV px) in a VideoView."""
    view.show_region(center_px, width_px)
    QtCore.QCoreApplication.processEvents()


def click_view(controller, camera: int, xy_px, button=QtCore.Qt.MouseButton.LeftButton):
    """Click the viewport of a view where image pixel ``xy_px`` is shown; returns the widget point used."""
    view = controller.views[camera]
    w = controller.px_to_widget(camera, xy_px)
    pt = QtCore.QPoint(int(round(w.x())), int(round(w.y())))
    QTest.mouseClick(view.viewport(), button, QtCore.Qt.KeyboardModifier.NoModifier, pt)
    QtCore.QCoreApplication.processEvents()
    return pt


def press_key(window, key: str) -> None:
    """Type a key sequence (e.g. ``"Ctrl+Z"``) into the window, as a user with a video view focused."""
    from PySide6 import QtGui

    window.activateWindow()
    QTest.qWaitForWindowActive(window, 5000)
    target = window.grid.views[0]
    target.setFocus()
    combo = QtGui.QKeySequence(key)[0]
    QTest.keyClick(target, combo.key(), combo.keyboardModifiers())
    QtCore.QCoreApplication.processEvents()
