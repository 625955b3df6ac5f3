"""Screenshots of part 2 on the demo session: annotation mode and the review panel.

Usage (under a display, e.g. ``xvfb-run -a -s '-screen 0 1920x1080x24'``)::

    python -m app.demo_session docs/images

writes ``annotation.png`` (clicks in three views of one bird, live reprojections
and residuals, the triangulated points in the 3D panel) and ``review.png``
(QA flags of the demo listed, one selected, annotation vs prediction side by side).
Edits and QA results go to a temporary workspace, never the cached demo.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _wait(app, win, frame, timeout_s=60.0):
    import time

    from PySide6.QtTest import QTest

    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        app.processEvents()
        if win.session.playhead.frame == frame and win.is_settled():
            break
        QTest.qWait(20)
    for _ in range(10):
        app.processEvents()


def main(argv=None) -> int:
    """Write the two screenshots into the folder ``argv[0]`` (default ``docs/images``)."""
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else "docs/images")
    from .__main__ import demo_path
    from .gl_check import configure_vtk

    vtk_ok, reason = configure_vtk()
    from PySide6 import QtWidgets

    from pop3d.state.session import Session

    from .main_window import MainWindow
    from .background_jobs import qa_job

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    ws = Path(tempfile.mkdtemp(prefix="pop3d-shots-"))
    seq = demo_path()
    session = Session.open(seq, workspace=ws)
    win = MainWindow(session, vtk=vtk_ok, vtk_reason=reason)
    win.resize(1900, 1040)
    win.show()
    p2 = win.add_tools(workspace=ws)
    frame, bird = 150, 0
    session.playhead.frame = frame
    _wait(app, win, frame)
    ctrl, sp = p2.controller, session.species
    ctrl.set_bird(bird)
    rng = np.random.default_rng(0)
    for k, name in enumerate(sp.keypoint_names):
        p = sp.keypoint_point_index[k]
        for c in (0, 1, 2):
            uv = session.points2d[c, frame, bird, p]
            if np.isfinite(uv).all():
                slip = [9.0, -6.0] if (name == "hd_beak" and c == 2) else rng.normal(0, 0.6, 2)
                ctrl.place(c, uv + slip, keypoint=k)
    ctrl.set_keypoint(0)

    for c, view in enumerate(win.grid.views):  # zoom onto the bird, as a user would to click
        pts = session.points2d[c, frame, bird]
        pts = pts[np.isfinite(pts).all(-1)]
        if len(pts):
            lo, hi = pts.min(0), pts.max(0)
            m = 0.6 * max(hi - lo) + 10
            view.show_region((lo + hi) / 2, max(hi - lo) + 2 * m)
    _wait(app, win, frame)
    out.mkdir(parents=True, exist_ok=True)
    win.save_screenshot(out / "annotation.png")
    gen = qa_job(Path(seq), ws)
    try:
        while True:
            next(gen)
    except StopIteration as stop:
        p2._on_qa(stop.value)
    p2.review_dock.raise_()
    rp = p2.review_panel
    if rp.table.rowCount():
        rp.select_row(0)
        rp.give_verdict("accept")
        rp.select_row(min(3, rp.table.rowCount() - 1))
        rp.give_verdict("reject")
    _wait(app, win, session.playhead.frame)
    rp.update_side_by_side()
    _wait(app, win, session.playhead.frame)
    win.save_screenshot(out / "review.png")
    print(f"wrote {out / 'annotation.png'} and {out / 'review.png'} (workspace {ws})")
    win.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
