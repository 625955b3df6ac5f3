"""HelpDialog: every keyboard shortcut once, grouped by menu, in a scrolling page that fits the window."""

from __future__ import annotations

import html

from PySide6 import QtWidgets

__all__ = ["HelpDialog", "MOUSE_HELP"]

MOUSE_HELP = ("Mouse: wheel zooms, drag pans, double click maximises a view; click or drag in the timeline "
              "seeks; click a bird in the 3D panel to select it; in annotation mode (F2) a left click "
              "places the current keypoint.")


class HelpDialog(QtWidgets.QDialog):
    """The shortcuts of a window, as (menu, keys, what it does) rows.

    Parameters
    ----------
    rows : list of (str, str, str)
    parent : QWidget
        The window: the dialog is at most 90 % of its height and scrolls.

    Attributes
    ----------
    browser : QTextBrowser
    """

    def __init__(self, rows, parent) -> None:
        super().__init__(parent)
        self.setWindowTitle("Keyboard shortcuts")
        lay = QtWidgets.QVBoxLayout(self)
        self.browser = QtWidgets.QTextBrowser(self)
        self.browser.setHtml(_page(rows))
        lay.addWidget(self.browser)
        close = QtWidgets.QDialogButtonBox(QtWidgets.QDialogButtonBox.StandardButton.Close, self)
        close.rejected.connect(self.close)
        lay.addWidget(close)
        self.resize(min(620, int(parent.width() * 0.9)), int(parent.height() * 0.9))

    def text(self) -> str:
        """The page as plain text."""
        return self.browser.toPlainText()


def _page(rows) -> str:
    out, menu = [], None
    for m, keys, text in rows:
        if m != menu:
            if menu is not None:
                out.append("</table>")
            out.append(f"<h4>{html.escape(m or 'Window')}</h4><table>")
            menu = m
        out.append(f"<tr><td><b>{html.escape(keys)}</b>&nbsp;&nbsp;</td><td>{html.escape(text)}</td></tr>")
    if menu is not None:
        out.append("</table>")
    return "".join(out) + f"<p>{html.escape(MOUSE_HELP)}</p>"
