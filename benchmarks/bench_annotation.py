"""Figures of the annotation tools (printed, never asserted).

* journal: one edit appended and fsynced (the cost of write-ahead safety);
* live triangulation of one frame (B birds x K keypoints, 4 cameras, 2-4 clicks each);
* click -> command -> live triangulation -> overlays of 4 views and the 3D panel redrawn,
  in the real window (needs a display: run under ``xvfb-run``);
* frame suggestions over a 36,000-frame sequence.

Run::

    xvfb-run -a -s '-screen 0 1920x1080x24' .venv/bin/python benchmarks/bench_annotation.py
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]


def _ms(samples):
    s = sorted(samples)
    return f"median {statistics.median(s) * 1e3:.2f} ms, p95 {s[int(0.95 * (len(s) - 1))] * 1e3:.2f} ms (n={len(s)})"


def bench_journal(n=200):
    from pop3d.annotation.store import SetPoint
    from pop3d.review.document import EditDocument
    from pop3d.species import default_species

    with tempfile.TemporaryDirectory() as tmp:
        doc = EditDocument.open(tmp, "T", ["Cam1", "Cam2", "Cam3", "Cam4"], ["a", "b"], default_species())
        t = []
        for i in range(n):
            cmd = SetPoint(doc.annotations, i % 4, i // 4, 0, i % 9, (10.0 + i, 20.0))
            t0 = time.perf_counter()
            doc.edits.push(cmd)
            t.append(time.perf_counter() - t0)
        t1 = time.perf_counter()
        EditDocument.open(tmp, "T", ["Cam1", "Cam2", "Cam3", "Cam4"], ["a", "b"], default_species())
        reopen = time.perf_counter() - t1
    print(f"journaled edit (append + fsync + apply): {_ms(t)}")
    print(f"reopen + replay of {n} edits: {reopen * 1e3:.1f} ms")


def bench_live(n=200, birds=10):
    from pop3d.export.demo import demo_points3d, demo_rig
    from pop3d.annotation.store import AnnotationStore, SetPoints
    from pop3d.annotation.live import live_triangulation
    from pop3d.species import default_species

    sp, cams = default_species(), demo_rig(size=(3840, 2160))
    p3 = demo_points3d(n_frames=1, n_birds=birds)[0]
    st = AnnotationStore([c.name for c in cams], [str(b) for b in range(birds)], list(sp.keypoint_names))
    rng = np.random.default_rng(0)
    entries = []
    for b in range(birds):
        for k, p in enumerate(sp.keypoint_point_index):
            for c in rng.choice(4, rng.integers(2, 5), replace=False):
                entries.append((int(c), 0, b, k, tuple(cams[c].project(p3[b, p][None])[0] + rng.normal(0, 1, 2))))
    SetPoints(st, entries).redo()
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        live_triangulation(st, 0, cams)
        t.append(time.perf_counter() - t0)
    print(f"live triangulation of one frame ({birds} birds x {len(sp.keypoints)} keypoints, 4 cameras): {_ms(t)}")


def bench_suggest(frames=36000):
    from pop3d.export.demo import demo_points3d, demo_rig
    from pop3d.annotation.suggest import suggest_frames
    from pop3d.species import default_species

    sp, cams = default_species(), demo_rig(size=(3840, 2160))
    p3 = demo_points3d(n_frames=frames, n_birds=1)
    t0 = time.perf_counter()
    suggest_frames(p3, cams, sp, 0, n=10)
    print(f"suggest 10 frames out of {frames}: {time.perf_counter() - t0:.2f} s")


def bench_click(n=72, vtk=True):
    from PySide6 import QtWidgets

    from app.gl_check import configure_vtk

    vtk_ok = configure_vtk()[0] and vtk
    from app.main_window import MainWindow
    from pop3d.synth.builder import walking_sequence
    from pop3d.state.session import Session

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    win = MainWindow(Session(walking_sequence()), vtk=vtk_ok)
    win.resize(1800, 1000)
    win.show()
    for _ in range(20):
        app.processEvents()
    with tempfile.TemporaryDirectory() as tmp:
        p2 = win.add_tools(workspace=tmp)
        ctrl = p2.controller
        s = win.session
        rng = np.random.default_rng(0)
        t = []
        for i in range(n):  # the true keypoints with 0.5 px click noise, 4 views x 9 keypoints per frame
            f, k, c = 20 + i // 36, (i // 4) % 9, i % 4
            s.playhead.frame = f
            app.processEvents()
            uv = s.points2d[c, f, 0, s.species.keypoint_point_index[k]] + rng.normal(0, 0.5, 2)
            t0 = time.perf_counter()
            ctrl.place(c, uv, keypoint=k)
            app.processEvents()
            t.append(time.perf_counter() - t0)
        print(f"click -> journaled command -> triangulation -> 4 views + 3D redrawn ({'VTK' if vtk_ok else 'no VTK'}): "
              f"{_ms(t)}")
        win.close()


if __name__ == "__main__":
    bench_journal()
    bench_live()
    bench_suggest()
    bench_click(vtk=False)
    bench_click()
