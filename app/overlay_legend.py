"""OverlayLegend: what each overlay symbol means, a checkbox per layer, the plan's keypoints and the birds.

The legend draws each layer's symbol exactly as the video views do
(:data:`app.overlay_style.STYLES`), lists the species plan's keypoints in
annotation order with the colours they are drawn in (the plan's, moved off the
identity colours: :func:`app.colors.keypoint_colors`) and the birds in their
identity colours. Its checkboxes write the session's shared
:class:`~pop3d.state.layers.Layers`; it follows changes made elsewhere (View menu).

:func:`install` puts the legend in a dock of a MainWindow, with a View-menu entry
(Ctrl+L) that shows or hides it.
"""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from pop3d.color_difference import delta_e2000_lab as delta_e2000
from pop3d.color_difference import srgb_to_lab
from pop3d.state.layers import LAYER_HELP, LAYER_TITLES, layers_for

from .colors import bird_color, keypoint_colors
from .overlay_style import MARKER_FILL, STYLES

__all__ = ["OverlayLegend", "install", "layer_icon", "LEGEND_KEY"]

#: shortcut that shows / hides the legend dock
LEGEND_KEY = "Ctrl+L"
_ICON = 22  # px


class OverlayLegend(QtWidgets.QWidget):
    """Legend and layer switches of a session's video overlays.

    Parameters
    ----------
    session : Session
    parent : QWidget, optional

    Attributes
    ----------
    checks : dict of str -> QCheckBox
        One per layer, in legend order.
    keypoint_list, bird_list : QListWidget
        The plan's keypoints (``"<n>  <name>"``, drawn colour as icon) and the birds.
    """

    def __init__(self, session, parent=None) -> None:
        super().__init__(parent)
        self.session = session
        self.layers = layers_for(session)
        sp = session.species
        self.colors = keypoint_colors([k.rgb for k in sp.keypoints])
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addWidget(_heading("Layers", self))
        self.checks: dict[str, QtWidgets.QCheckBox] = {}
        sample = _sample_colour(self.colors, bird_color(0))
        for name in self.layers.names:
            box = QtWidgets.QCheckBox(LAYER_TITLES.get(name, name), self)
            box.setIcon(layer_icon(name, sample, bird_color(0)))
            box.setIconSize(QtCore.QSize(_ICON, _ICON))
            box.setToolTip(LAYER_HELP.get(name, ""))
            box.setChecked(self.layers.visible(name))
            box.toggled.connect(lambda on, n=name: self.layers.set_visible(n, on))
            self.checks[name] = box
            lay.addWidget(box)
        lay.addWidget(_heading(f"Keypoints ({sp.name})", self))
        self.keypoint_list = _list(self)
        for k, (kp, rgb) in enumerate(zip(sp.keypoints, self.colors)):
            item = QtWidgets.QListWidgetItem(layer_icon("keypoints", rgb, (150, 150, 150)), f"{k + 1}  {kp.name}")
            item.setData(QtCore.Qt.ItemDataRole.UserRole, rgb)
            self.keypoint_list.addItem(item)
        lay.addWidget(self.keypoint_list, 2)
        lay.addWidget(_heading("Birds", self))
        self.bird_list = _list(self)
        for b, name in enumerate(session.birds):
            self.bird_list.addItem(QtWidgets.QListWidgetItem(layer_icon("boxes", (0, 0, 0), bird_color(b)), name))
        lay.addWidget(self.bird_list, 1)
        self.layers.changed.connect(self._on_layer_changed)

    def keypoint_entries(self) -> list[tuple[str, tuple[int, int, int]]]:
        """(name, drawn RGB) of every keypoint row, in annotation order."""
        out = []
        for r in range(self.keypoint_list.count()):
            item = self.keypoint_list.item(r)
            out.append((item.text().split(None, 1)[1], tuple(item.data(QtCore.Qt.ItemDataRole.UserRole))))
        return out

    def detach(self) -> None:
        """Stop following the layers (before closing)."""
        self.layers.changed.disconnect(self._on_layer_changed)

    def _on_layer_changed(self, name: str, on: bool) -> None:
        box = self.checks.get(name)
        if box is not None and box.isChecked() != on:
            box.setChecked(on)


def layer_icon(name: str, keypoint_rgb, identity_rgb) -> QtGui.QIcon:
    """The symbol of layer ``name`` as the views draw it, in the given colours."""
    st = STYLES[name]
    pix = QtGui.QPixmap(_ICON, _ICON)
    pix.fill(QtGui.QColor(40, 40, 44))
    p = QtGui.QPainter(pix)
    p.setRenderHint(QtGui.QPainter.RenderHint.Antialiasing)
    colour = {"keypoint": keypoint_rgb, "identity": identity_rgb, "marker": MARKER_FILL}
    c = _ICON / 2
    if st.kind == "symbol":
        rim = colour.get(st.outline)
        p.setPen(QtGui.QPen(QtGui.QColor(*rim), st.width) if rim else QtCore.Qt.PenStyle.NoPen)
        fill = colour.get(st.colour)
        p.setBrush(QtGui.QBrush(QtGui.QColor(*fill)) if fill else QtCore.Qt.BrushStyle.NoBrush)
        _draw_symbol(p, st.symbol, c, st.size / 2)
    elif st.kind == "line":
        p.setPen(QtGui.QPen(QtGui.QColor(*identity_rgb), st.width))
        p.drawLine(QtCore.QPointF(3, _ICON - 5), QtCore.QPointF(_ICON - 3, 5))
    elif st.kind == "box":
        p.setPen(QtGui.QPen(QtGui.QColor(*identity_rgb), st.width))
        p.drawRect(QtCore.QRectF(4, 5, _ICON - 8, _ICON - 10))
    else:
        p.setPen(QtGui.QColor(*identity_rgb))
        f = p.font()
        f.setBold(True)
        f.setPixelSize(11)
        p.setFont(f)
        p.drawText(pix.rect(), QtCore.Qt.AlignmentFlag.AlignCenter, "ID")
    p.end()
    return QtGui.QIcon(pix)


def _draw_symbol(p: QtGui.QPainter, symbol: str, c: float, r: float) -> None:
    if symbol == "o":
        p.drawEllipse(QtCore.QPointF(c, c), r, r)
    elif symbol == "s":
        p.drawRect(QtCore.QRectF(c - r, c - r, 2 * r, 2 * r))
    elif symbol == "x":
        p.drawLine(QtCore.QPointF(c - r, c - r), QtCore.QPointF(c + r, c + r))
        p.drawLine(QtCore.QPointF(c - r, c + r), QtCore.QPointF(c + r, c - r))
    else:  # "+"
        p.drawLine(QtCore.QPointF(c - r, c), QtCore.QPointF(c + r, c))
        p.drawLine(QtCore.QPointF(c, c - r), QtCore.QPointF(c, c + r))


def _sample_colour(colors, identity) -> tuple[int, int, int]:
    """The keypoint colour that stands out most against ``identity`` (for the layer icons)."""
    if not colors:
        return (255, 255, 255)
    d = delta_e2000(srgb_to_lab(np.array(colors, float)), srgb_to_lab(np.array(identity, float))[None])
    return tuple(colors[int(np.argmax(d))])


def _heading(text: str, parent) -> QtWidgets.QLabel:
    label = QtWidgets.QLabel(f"<b>{text}</b>", parent)
    label.setWordWrap(True)
    return label


def _list(parent) -> QtWidgets.QListWidget:
    w = QtWidgets.QListWidget(parent)
    w.setIconSize(QtCore.QSize(_ICON, _ICON))
    w.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.NoSelection)
    w.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
    return w


def install(window, show: bool = False) -> QtWidgets.QDockWidget:
    """Add the legend of ``window.session`` as a dock of ``window`` (a MainWindow), once.

    Adds "Show legend" (:data:`LEGEND_KEY`) and the 3D panel's "Centre 3D view on the selected
    bird" (its own action, key C, once the panel is built) to the View menu, and keeps the View
    menu's "Show <layer>" checkboxes in step with the legend's. Returns the dock (``window.legend_dock``).
    """
    dock = getattr(window, "legend_dock", None)
    if dock is not None:
        dock.setVisible(show or dock.isVisible())
        return dock
    legend = OverlayLegend(window.session, window)
    scroll = QtWidgets.QScrollArea(window)
    scroll.setWidget(legend)
    scroll.setWidgetResizable(True)
    dock = QtWidgets.QDockWidget("Legend", window)
    dock.setObjectName("legend_dock")
    dock.setWidget(scroll)
    window.addDockWidget(QtCore.Qt.DockWidgetArea.RightDockWidgetArea, dock)
    dock.setVisible(show)
    act = dock.toggleViewAction()
    act.setText("Show &legend")
    act.setShortcut(QtGui.QKeySequence(LEGEND_KEY))
    act.setShortcutContext(QtCore.Qt.ShortcutContext.WindowShortcut)
    window.addAction(act)
    view_menu = next((a.menu() for a in window.menuBar().actions()
                      if a.menu() is not None and a.text().replace("&", "") == "View"), None)
    if view_menu is not None:
        view_menu.addAction(act)
        _add_scene_focus(window, view_menu)
    _sync_view_menu(window, legend.layers)
    window.legend_dock, window.legend = dock, legend
    return dock


def _add_scene_focus(window, view_menu) -> None:
    """List the 3D panel's focus action in the View menu (the same QAction: one shortcut, no ambiguity)."""
    def add(scene) -> None:
        act = getattr(scene, "focus_action", None)
        if act is not None and act not in view_menu.actions():
            view_menu.addAction(act)

    add(window.scene)
    window.scene_ready.connect(add)


def _sync_view_menu(window, layers) -> None:
    """Tick the View menu's "Show <layer>" actions when the layer changes elsewhere."""
    by_name = {a.text().replace("&", "")[5:]: a for a in getattr(window, "_view_actions", [])
               if a.isCheckable() and a.text().startswith("Show ")}

    def follow(name: str, on: bool) -> None:
        act = by_name.get(name)
        if act is not None and act.isChecked() != on:
            act.setChecked(on)

    layers.changed.connect(follow)
    window.destroyed.connect(lambda *_: layers.changed.disconnect(follow))
