"""The question asked when the autosave of unsaved edits is older than the files on disk."""

from __future__ import annotations

from PySide6 import QtWidgets

__all__ = ["ask_stale_journal"]


def ask_stale_journal(parent):
    """An ``on_stale`` for :meth:`EditDocument.open`: asks restore over / merge / set aside (interactive only)."""
    def ask(doc, changed) -> str:
        box = QtWidgets.QMessageBox(parent)
        box.setWindowTitle("Autosave is older than the files")
        names = ", ".join(doc.path_of(n).name for n in changed)
        box.setText(f"The files ({names}) changed on disk after the autosave of unsaved edits was written "
                    "(another program, or pop3d on the command line).")
        box.setInformativeText("Restore over: show the autosave, replacing the newer files' content.\n"
                               "Merge: the newer files plus your unsaved edits.\n"
                               "Set aside: the newer files; the autosave is kept as a dated copy.")
        buttons = {box.addButton("Restore over", QtWidgets.QMessageBox.ButtonRole.DestructiveRole): "restore",
                   box.addButton("Merge", QtWidgets.QMessageBox.ButtonRole.AcceptRole): "merge",
                   box.addButton("Set aside", QtWidgets.QMessageBox.ButtonRole.RejectRole): "aside"}
        box.exec()
        return buttons.get(box.clickedButton(), "aside")

    return ask
