"""The menus and shortcuts of the annotation and review tools (Edit, Annotate, Review, Tools).

Every action is added to the menu and to the window (so its shortcut works wherever the
focus is in the window) and calls a method of :class:`app.annotation_tools.AnnotationTools`
or of its controller and flag review.
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6 import QtCore, QtGui, QtWidgets

from .batch_dialog import install_batch_action

__all__ = ["add_action", "build_tool_menus"]


def add_action(window: QtWidgets.QMainWindow, menu: QtWidgets.QMenu, text: str, keys: str | list[str] | None,
               handler: Callable[[], object]) -> QtGui.QAction:
    """An action ``text`` in ``menu`` calling ``handler()``, with window-wide shortcut(s) ``keys``."""
    act = QtGui.QAction(text, window)
    if keys:
        act.setShortcuts([QtGui.QKeySequence(k) for k in ([keys] if isinstance(keys, str) else keys)])
        act.setShortcutContext(QtCore.Qt.ShortcutContext.WindowShortcut)
    act.triggered.connect(lambda _=False: handler())
    menu.addAction(act)
    window.addAction(act)
    return act


def build_tool_menus(tools) -> tuple[QtGui.QAction, QtGui.QAction, QtGui.QAction]:
    """Add the Edit, Annotate, Review and Tools menus of ``tools`` to its window's menu bar.

    Returns
    -------
    (undo, redo, batch) : QAction
        The actions whose text or state follows the document (undo, redo) or the tests use (batch).
    """
    bar, c = tools.window.menuBar(), tools.controller
    edit, undo, redo = _edit_menu(tools, bar)
    kp = edit.addMenu("Keypoint")
    names = tools.session.species.keypoint_names
    for k, name in enumerate(names[:9]):
        _add(tools, kp, name, str(k + 1), lambda k=k: c.set_keypoint(k))
    _add(tools, kp, "Next keypoint (any number: also the list in the Annotate panel)", "`",
         lambda: c.set_keypoint((c.keypoint + 1) % len(names)))
    _add(tools, kp, "Previous keypoint", "~", lambda: c.set_keypoint((c.keypoint - 1) % len(names)))
    _add(tools, edit, "Next bird to annotate", "Ctrl+Tab", lambda: c.set_bird(c.bird + 1))  # the session's bird
    ann = bar.addMenu("&Annotate")
    _add(tools, ann, "Annotation panel (open / to the front / close)", "F2",
         lambda: tools.toggle_dock(tools.annotation_dock))
    _add(tools, ann, "Suggest frames", None, tools.annotation_panel.suggest)
    _add(tools, ann, "Build template", "Ctrl+T", tools.build_template)
    _add(tools, ann, "Propagate", "Ctrl+P", tools.propagate)
    _review_menu(tools, bar)
    menu = bar.addMenu("&Tools")
    _add(tools, menu, "Export dataset...", None, tools.open_export)
    _add(tools, menu, "Species editor...", None, tools.open_species_editor)
    _add(tools, menu, "New recording...", None, tools.open_wizard)
    return undo, redo, install_batch_action(menu, tools.window)


def _add(tools, menu, text, keys, handler) -> QtGui.QAction:
    return add_action(tools.window, menu, text, keys, handler)


def _edit_menu(tools, bar) -> tuple[QtWidgets.QMenu, QtGui.QAction, QtGui.QAction]:
    """Edit: undo, redo, save, not visible, delete."""
    c = tools.controller
    edit = bar.addMenu("&Edit")
    undo = _add(tools, edit, "Undo", "Ctrl+Z", c.undo)
    redo = _add(tools, edit, "Redo", ["Ctrl+Shift+Z", "Ctrl+Y"], c.redo)
    _add(tools, edit, "Save annotations, verdicts and fixes", "Ctrl+S", tools.save)
    edit.addSeparator()
    _add(tools, edit, "Mark keypoint not visible (in the last view clicked)", "N", c.mark_not_visible)
    _add(tools, edit, "Delete keypoint (in the last view clicked)", "Del", c.delete)
    return edit, undo, redo


def _review_menu(tools, bar) -> None:
    """Review: the panel (F3), verdict keys that move on to the next unreviewed flag, QA, gap filling."""
    rev, fr = bar.addMenu("&Review"), tools.flag_review
    _add(tools, rev, "Review panel (open / to the front / close)", "F3", lambda: tools.toggle_dock(tools.review_dock))
    _add(tools, rev, "Accept flagged frame, next unreviewed", "A", lambda: fr.act("accept"))
    _add(tools, rev, "Reject flagged frame, next unreviewed", "R", lambda: fr.act("reject"))
    _add(tools, rev, "Fix flagged frame from the clicks, next unreviewed", "X", lambda: fr.act("fix"))
    _add(tools, rev, "Next unreviewed flag", "U", lambda: fr.act("next_unreviewed"))
    _add(tools, rev, "Run QA", None, tools.run_qa)
    _add(tools, rev, "Fill gaps (linear, display)", None, tools.fill_gaps)
