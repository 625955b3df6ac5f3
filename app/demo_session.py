"""The README's screenshots, taken on the shipped window (``build_window``) over the demo session.

Usage (under a display, e.g. ``xvfb-run -a -s '-screen 0 1920x1080x24'``)::

    python -m app.demo_session docs/images

writes

* ``app-demo.png``: the whole window at 1800x1000 (four views, 3D panel, timeline);
* ``annotation.png``: annotation mode (F2): clicks in three views of one bird, live
  reprojections, the keypoint list;
* ``review.png``: review mode (F3) on a flagged frame reached with PgDown: the flag strip,
  the full-resolution crops side by side, the verdict lane;
* ``app-1024x700.png``: both docks open in a 1024x700 window;
* ``species-editor.png``: the species editor on the demo's body plan.

The demo's workspace is copied to a temporary folder first: clicks and verdicts never reach
the cached demo.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PySide6 import QtGui, QtWidgets
from PySide6.QtTest import QTest

from pop3d.io.layout import WORKSPACE_NAME
from pop3d.state.session import Session

from .__main__ import build_window, demo_path
from .gl_check import configure_vtk

__all__ = ["main"]


def _settle(app, win, timeout_s: float = 60.0) -> None:
    """Process events until every view shows the playhead's frame and the 3D panel has rendered."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        app.processEvents()
        if win.is_settled():
            break
        QTest.qWait(20)
    QTest.qWait(200)
    app.processEvents()


def _key(win, shortcut: str, app) -> None:
    """Trigger the window's action bound to ``shortcut`` (as pressing it does), then settle."""
    seq = QtGui.QKeySequence(shortcut)
    actions = [a for a in win.findChildren(QtGui.QAction) if seq in a.shortcuts()]
    if not actions:
        raise RuntimeError(f"no action is bound to {shortcut}")
    actions[0].trigger()
    _settle(app, win)


def _click_bird(win, frame: int, bird: int) -> None:
    """Simulated clicks of every keypoint of ``bird`` in three views (0.6 px noise), zoomed in as a user would."""
    s, ctrl = win.session, win.tools.controller
    ctrl.set_bird(bird)
    rng = np.random.default_rng(0)
    for k in range(len(s.species.keypoint_names)):
        p = s.species.keypoint_point_index[k]
        for c in (0, 1, 2):
            uv = s.points2d[c, frame, bird, p]
            if np.isfinite(uv).all():
                ctrl.place(c, uv + rng.normal(0, 0.6, 2), keypoint=k)
    ctrl.set_keypoint(0)
    for c, view in enumerate(win.grid.views):
        pts = s.points2d[c, frame, bird]
        pts = pts[np.isfinite(pts).all(-1)]
        if len(pts):
            lo, hi = pts.min(0), pts.max(0)
            view.show_region((lo + hi) / 2, 2.2 * max(hi - lo) + 20)


def main(argv=None) -> int:
    """Write the screenshots into the folder ``argv[0]`` (default ``docs/images``)."""
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else "docs/images")
    out.mkdir(parents=True, exist_ok=True)
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    vtk_ok, reason = configure_vtk()
    seq = demo_path()
    ws = Path(tempfile.mkdtemp(prefix="pop3d-shots-")) / WORKSPACE_NAME
    shutil.copytree(seq / WORKSPACE_NAME, ws, ignore=shutil.ignore_patterns("autosave"))
    session = Session.open(seq, workspace=ws)
    win = build_window(session, (1800, 1000), 150, vtk_ok, reason, settings=None)
    _settle(app, win)
    win.save_screenshot(out / "app-demo.png")

    _key(win, "F2", app)
    _click_bird(win, 150, 0)
    _settle(app, win)
    win.save_screenshot(out / "annotation.png")
    for view in win.grid.views:
        view.reset_zoom()

    _key(win, "F3", app)
    _key(win, "PgDown", app)
    _key(win, "PgDown", app)
    QTest.qWait(3000)  # the full-resolution crop of the flagged frame
    _settle(app, win)
    win.save_screenshot(out / "review.png")

    win.resize(1024, 700)
    _settle(app, win)
    win.save_screenshot(out / "app-1024x700.png")

    dlg = win.tools.open_species_editor()
    QTest.qWait(300)
    dlg.grab().save(str(out / "species-editor.png"))
    dlg.close()
    names = ", ".join(p.name for p in sorted(out.glob("*.png")))
    print(f"wrote {names} in {out} (workspace {ws})")
    win.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
