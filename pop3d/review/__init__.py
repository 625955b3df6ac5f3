"""The user's review work, GUI-free: verdicts, manual fixes, the edit journal.

Modules: :mod:`.verdicts` (``QA/verdicts.csv``), :mod:`.fixes` (``QA/fixes.csv``),
:mod:`.journal` (write-ahead journal over the undo History), :mod:`.document`
(the three stores + History + journal of one sequence). Annotation-time code (the click
store, frame suggestions, live triangulation) is in :mod:`pop3d.annotation`.

The names below load lazily: ``pop3d.workspace`` reads and writes the verdict and fix files
through :mod:`.verdicts` and :mod:`.fixes`, while :mod:`.document` is built on the
``Workspace``; importing the whole package from either side would be an import cycle.
"""

from __future__ import annotations

from ..lazy import lazy_exports

_API = {
    "EditDocument": "document",
    "FixStore": "fixes", "SetFix": "fixes", "apply_fixes": "fixes",
    "VERDICTS": "verdicts", "SetVerdict": "verdicts", "VerdictStore": "verdicts",
}

__all__ = list(_API)

__getattr__, __dir__ = lazy_exports(__name__, _API, globals())
