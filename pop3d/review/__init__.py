"""The user's review work, GUI-free: verdicts, manual fixes, the edit journal, frame suggestions, live triangulation.

Modules: :mod:`.verdicts` (``QA/verdicts.csv``), :mod:`.fixes` (``QA/fixes.csv``),
:mod:`.journal` (write-ahead journal over the undo History), :mod:`.document`
(the three stores + History + journal of one sequence), :mod:`.suggest`
(frames to annotate), :mod:`.live` (triangulation of one frame's clicks).
"""

from .document import EditDocument
from .fixes import FixStore, SetFix, apply_fixes
from .live import LiveResult, live_triangulation
from .suggest import suggest_frames
from .verdicts import VERDICTS, SetVerdict, VerdictStore

__all__ = ["EditDocument", "FixStore", "SetFix", "apply_fixes", "LiveResult", "live_triangulation",
           "suggest_frames", "VERDICTS", "SetVerdict", "VerdictStore"]
