"""Timeline redraw at the paper's largest scale: a real Session of 36,000 frames x 10 birds (prints figures).

Issue 15's target: the timeline stays <= 50 ms per redraw. Measured on a
:class:`~pop3d.state.session.Session` (not hand-made lanes), with 5 % of
(frame, bird) flagged, mo-cap gaps, annotated frames and verdicts of all three
kinds (so the verdict lane is drawn as three colour layers):

* ``redraw``: re-pooling the visible range into the lane image (zoom, pan,
  resize): :attr:`TimelineView.last_draw_ms` and the wall time with the repaint;
* ``verdict``: one more verdict given, as the app does it (``Session.set_lanes``
  -> ``data_changed`` -> the lanes rebuilt from the session -> redraw + repaint);
* ``cursor``: a frame change (the cursor moves, nothing is re-pooled).

Run under a real X server::

    xvfb-run -a -s '-screen 0 1920x1080x24' .venv/bin/python benchmarks/bench_timeline.py

The machine's 1-minute load average is printed before and after: other jobs on
a shared machine inflate every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


def make_session(n_frames: int = 36000, n_birds: int = 10, flagged: float = 0.05, seed: int = 0):
    """A Session of ``n_frames`` x ``n_birds`` (pigeon plan, 4 cameras) with flags, gaps, clicks and verdicts."""
    from pop3d.species import default_species
    from pop3d.state.session import Flags, Session

    rng = np.random.default_rng(seed)
    sp = default_species()
    pts = rng.normal(0, 100, (n_frames, n_birds, sp.n_points, 3))
    gap = rng.random((n_frames, n_birds)) < 0.01
    pts[gap] = np.nan
    cams = [SimpleNamespace(name=f"Cam{c + 1}", size=(3840, 2160)) for c in range(4)]
    seq = SimpleNamespace(name="bench", path=Path("/nonexistent"), species=sp, cameras=cams, points3d=pts,
                          birds=[f"b{b:02d}" for b in range(n_birds)], bbox=None, metadata={"fps": 29.97},
                          points2d=np.broadcast_to(np.nan, (4, n_frames, n_birds, sp.n_points, 2)))
    f, b = np.nonzero(rng.random((n_frames, n_birds)) < flagged)
    flags = Flags(f.astype(np.int64), b.astype(np.int64), rng.integers(-1, 2, f.size),
                  rng.choice(np.array(["gesd", "fit_residual", "detector"], object), f.size), rng.random(f.size))
    annotated = np.zeros((n_frames, n_birds), bool)
    annotated[::600] = True
    kinds = np.zeros((n_frames, n_birds), np.uint8)
    pick = rng.random(f.size) < 0.3  # a third of the flags reviewed, all three verdicts
    kinds[f[pick], b[pick]] = rng.integers(1, 4, int(pick.sum()))
    return Session(seq, points2d=seq.points2d, flags=flags, annotated=annotated, verdict_kinds=kinds,
                   verdicts=kinds > 0)


def _ms(values) -> tuple[float, float, float]:
    v = np.asarray(values) * 1e3
    return float(np.percentile(v, 50)), float(np.percentile(v, 95)), float(v.max())


def bench(app, session, repeats: int = 40) -> dict:
    """Figures (ms) of the three kinds of redraw on a shown 1800 x 300 TimelineView."""
    from app.timeline_view import TimelineView

    tl = TimelineView(session)
    tl.resize(1800, 300)
    tl.show()
    app.processEvents()
    n = session.n_frames
    pooled, wall = [], []
    for k in range(repeats):  # zoom in and out around the middle, then pan
        span = n * (0.5 + 0.45 * np.cos(k / 6)) if k < repeats // 2 else 3000
        start = (k - repeats // 2) * (n // repeats) if k >= repeats // 2 else (n - span) / 2
        t0 = time.perf_counter()
        tl.show_range(start, start + span)
        tl.repaint()
        wall.append(time.perf_counter() - t0)
        pooled.append(tl.last_draw_ms / 1e3)
    tl.show_range(0, n - 1)
    verdict, rng = [], np.random.default_rng(1)
    for _ in range(max(repeats // 4, 5)):
        kinds = session.verdict_kinds.copy()
        kinds[rng.integers(n), rng.integers(len(session.birds))] = rng.integers(1, 4)
        t0 = time.perf_counter()
        session.set_lanes(verdict_kinds=kinds)  # data_changed: the timeline reloads from the session
        tl.repaint()
        verdict.append(time.perf_counter() - t0)
    cursor = []
    for k in range(repeats):
        t0 = time.perf_counter()
        session.playhead.frame = (k * 997) % n
        tl.repaint()
        cursor.append(time.perf_counter() - t0)
    tl.close()
    out = {"frames": n, "birds": len(session.birds), "lanes": len(tl.lanes.names), "flags": len(session.flags)}
    for name, vals in (("redraw_pool", pooled), ("redraw_wall", wall), ("verdict_reload_wall", verdict),
                       ("cursor_wall", cursor)):
        p50, p95, mx = _ms(vals)
        out.update({f"{name}_ms_p50": p50, f"{name}_ms_p95": p95, f"{name}_ms_max": mx})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=36000)
    p.add_argument("--birds", type=int, default=10)
    p.add_argument("--repeats", type=int, default=40)
    args = p.parse_args(argv)
    from PySide6 import QtWidgets

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    load_before = os.getloadavg()[0]
    figures = bench(app, make_session(args.frames, args.birds), args.repeats)
    figures = {"load_average_1min_start": load_before, **figures, "load_average_1min_end": os.getloadavg()[0]}
    print(json.dumps({k: round(v, 2) if isinstance(v, float) else v for k, v in figures.items()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
