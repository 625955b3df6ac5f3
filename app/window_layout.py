"""The main window's layout: how the top row is split, and keeping the layout between sessions.

* :func:`split_top` is the rule (pure arithmetic, tested alone): the video grid
  keeps its width (a share of the window's width: 61 % unless the user dragged
  it elsewhere); the 3D panel gets what is left, and is hidden
  when that is less than :data:`SCENE_MIN_WIDTH` px (or the user hid it, F4); only
  then does the grid get less than its width. So opening a tool dock takes its
  room from the 3D panel first.
* :class:`PanelFit` applies the rule whenever the top row changes size (window
  resized, a dock shown or hidden) and remembers a width the user drags to.
* :func:`save_layout` / :func:`restore_layout` keep the docks, splitters, the 3D
  panel's state and the window geometry in ``QSettings``. Anything that does not
  restore (another version, a corrupt file, a value of the wrong type) is ignored
  and the default layout stays; :func:`app_settings` is the app's settings store.
"""

from __future__ import annotations

from PySide6 import QtCore

__all__ = ["SCENE_MIN_WIDTH", "LAYOUT_VERSION", "split_top", "PanelFit", "app_settings", "save_layout",
           "restore_layout"]

#: below this width the 3D panel is hidden and the video grid gets its room (px)
SCENE_MIN_WIDTH = 200
#: saved layouts of another version are ignored
LAYOUT_VERSION = 1
_GROUP = "layout"


def split_top(total: int, grid_width: int, scene_wanted: bool, scene_min: int = SCENE_MIN_WIDTH) -> tuple[int, int]:
    """(grid px, 3D panel px) for a top row ``total`` px wide; 0 for the panel means hidden.

    The grid keeps ``grid_width`` and the panel takes the rest, unless the rest is below
    ``scene_min`` or the panel is not wanted: then the grid takes everything.
    """
    total = max(int(total), 0)
    scene = total - max(int(grid_width), 0)
    if not scene_wanted or scene < scene_min:
        return total, 0
    return total - scene, scene


class PanelFit(QtCore.QObject):
    """Keeps a window's top splitter (video grid | 3D panel) split by :func:`split_top`.

    Parameters
    ----------
    window : MainWindow
        Its ``scene`` (the 3D panel, replaced once when built late) and ``scene_action`` (F4).
    splitter : QSplitter
        Grid at index 0, 3D panel at index 1.

    Attributes
    ----------
    grid_fraction : float
        The grid's width as a share of the window's width (the user's drag keeps it); docks do
        not change the window's width, so opening one leaves the grid as it is.
    scene_wanted : bool
    """

    def __init__(self, window, splitter) -> None:
        super().__init__(window)
        self.window, self.splitter = window, splitter
        self.grid_fraction = 1100 / 1800
        self.scene_wanted = True
        self._busy = False
        splitter.splitterMoved.connect(self._on_moved)
        splitter.installEventFilter(self)

    def fit(self) -> None:
        """Split now (see :func:`split_top`); shows or hides the 3D panel."""
        w = self.window
        if self._busy or getattr(w, "_shut", False):
            return
        sp = self.splitter
        grid, scene = split_top(sp.width() - sp.handleWidth(), self.grid_width, self.scene_wanted)
        self._busy = True
        try:
            if (scene > 0) != w.scene.isVisible():
                w.scene.setVisible(scene > 0)
                if scene > 0:
                    QtCore.QTimer.singleShot(0, w.scene.render_now)
            sp.setSizes([grid, scene])
        finally:
            self._busy = False
        QtCore.QTimer.singleShot(0, w._check_settled)

    @property
    def grid_width(self) -> int:
        """The width the grid keeps now (px)."""
        return int(round(self.grid_fraction * self.window.width()))

    def fit_soon(self, *_) -> None:
        """Split once the current events are done (after a dock changed the room)."""
        QtCore.QTimer.singleShot(0, self.fit)

    def set_scene_wanted(self, on: bool) -> None:
        """Show (when there is room) or hide the 3D panel."""
        self.scene_wanted = bool(on)
        act = getattr(self.window, "scene_action", None)
        if act is not None and act.isChecked() != self.scene_wanted:
            act.setChecked(self.scene_wanted)
        self.fit()

    def scene_replaced(self) -> None:
        """The 3D panel was built (deferred): split for it."""
        self.fit()

    def eventFilter(self, obj, event):  # noqa: N802 (Qt override)
        if obj is self.splitter and event.type() == QtCore.QEvent.Type.Resize:
            self.fit_soon()
        return False

    def _on_moved(self, _pos: int, _index: int) -> None:
        """The user dragged the handle: keep that grid width (dragged shut: the panel is not wanted)."""
        if self._busy:
            return
        grid, scene = self.splitter.sizes()
        self.grid_fraction = grid / max(self.window.width(), 1)
        if scene == 0 and self.scene_wanted:
            self.set_scene_wanted(False)


def app_settings() -> QtCore.QSettings:
    """The app's settings store (per user; tests point ``QSettings.setPath`` elsewhere)."""
    return QtCore.QSettings(QtCore.QSettings.Format.IniFormat, QtCore.QSettings.Scope.UserScope, "pop3d", "pop3d-app")


def save_layout(window, settings: QtCore.QSettings) -> None:
    """Write the window's layout (docks, splitters, 3D panel, geometry) to ``settings``."""
    settings.beginGroup(_GROUP)
    settings.setValue("version", LAYOUT_VERSION)
    settings.setValue("geometry", window.saveGeometry())
    settings.setValue("state", window.saveState(LAYOUT_VERSION))
    settings.setValue("top", window._top.saveState())
    settings.setValue("main", window._top.parentWidget().saveState())
    settings.setValue("grid_fraction", float(window.panels.grid_fraction))
    settings.setValue("scene_wanted", bool(window.panels.scene_wanted))
    settings.endGroup()
    settings.sync()


def restore_layout(window, settings: QtCore.QSettings, geometry: bool = True) -> bool:
    """Lay the window out as ``settings`` saved it; False (layout unchanged) when it does not restore.

    ``geometry``: also the window's size and place (False: keep the size asked for).
    """
    if settings.status() != QtCore.QSettings.Status.NoError:
        return False
    settings.beginGroup(_GROUP)
    try:
        got = {k: settings.value(k) for k in ("version", "geometry", "state", "top", "main", "grid_fraction",
                                              "scene_wanted")}
    finally:
        settings.endGroup()
    try:
        if int(got["version"]) != LAYOUT_VERSION:
            return False
        grid_fraction = float(got["grid_fraction"])
        wanted = str(got["scene_wanted"]).lower() in ("true", "1")
    except (TypeError, ValueError):
        return False
    blobs = [got[k] for k in ("geometry", "state", "top", "main")]
    if not 0.0 < grid_fraction <= 1.0 or not all(isinstance(b, (QtCore.QByteArray, bytes)) for b in blobs):
        return False
    return _apply(window, blobs, grid_fraction, wanted, geometry)


def _apply(window, blobs, grid_fraction: float, wanted: bool, geometry: bool) -> bool:
    geo, state, top, main = (QtCore.QByteArray(b) for b in blobs)
    before = window.saveState(LAYOUT_VERSION), window._top.saveState(), window._top.parentWidget().saveState()
    ok = window.restoreState(state, LAYOUT_VERSION) and window._top.restoreState(top) \
        and window._top.parentWidget().restoreState(main)
    if not ok:  # half restored: put the default back
        window.restoreState(before[0], LAYOUT_VERSION)
        window._top.restoreState(before[1])
        window._top.parentWidget().restoreState(before[2])
        return False
    if geometry:
        window.restoreGeometry(geo)
    window.panels.grid_fraction = grid_fraction
    window.panels.set_scene_wanted(wanted)
    if window.tools is not None:
        window.tools._dock_sized = True  # the docks keep the restored width
    return True
