"""Where the app's edits go and how their document is opened.

:func:`workspace_for` picks the folder (the session's workspace, else the sequence's
``POP3DAP_Data``, else a new temporary folder); :func:`open_document` opens the
:class:`~pop3d.review.document.EditDocument` there, asking about a stale journal only
when a person can answer (:func:`interactive`), else setting it aside.
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from pathlib import Path

from PySide6 import QtGui, QtWidgets

from pop3d.review.document import EditDocument
from pop3d.workspace import default_root

from .stale_journal_dialog import ask_stale_journal

__all__ = ["workspace_for", "interactive", "open_document"]

log = logging.getLogger(__name__)


def workspace_for(session) -> Path:
    """Where a session's edits go: its workspace, else ``<sequence>/POP3DAP_Data``, else a new temp folder."""
    if session.workspace_root is not None:
        return Path(session.workspace_root)
    seq_path = Path(session.sequence.path or "")
    if seq_path.is_dir():
        return default_root(seq_path)
    return Path(tempfile.mkdtemp(prefix="pop3d-unsaved-"))  # a sequence with no folder (made in memory)


def interactive() -> bool:
    """True when a person can answer a dialog.

    False without a display (offscreen/minimal platform), under tests (pytest), with
    ``POP3D_NONINTERACTIVE`` set (batch) and for ``pop3d-app --screenshot`` or ``--dump-state``.
    """
    app = QtWidgets.QApplication.instance()
    if app is None or os.environ.get("POP3D_NONINTERACTIVE") or os.environ.get("PYTEST_CURRENT_TEST"):
        return False
    if "--screenshot" in sys.argv or "--dump-state" in sys.argv:
        return False
    return QtGui.QGuiApplication.platformName() not in ("offscreen", "minimal", "")


def open_document(root, session, parent: QtWidgets.QWidget | None) -> EditDocument:
    """Open the edits of ``root`` for ``session``; a stale journal is asked about (dialogs over ``parent``)
    when a person is there, else set aside. Problems and notices are logged."""
    s = session
    doc = EditDocument.open(root, s.sequence.name, [c.name for c in s.cameras],
                            s.birds, s.species, on_stale=ask_stale_journal(parent) if interactive() else None,
                            n_frames=s.n_frames)
    for line in doc.problems + ([doc.notice] if doc.notice else []):
        log.warning(line)
    return doc
