"""Benchmarks of the desktop app (prints figures; never a timed test).

Run under a real X server, as CI does::

    xvfb-run -a -s '-screen 0 1920x1080x24' .venv/bin/python benchmarks/bench_app.py

Figures:

* timeline: full redraw (new lanes + repaint) of 36,000 frames x 10 birds with
  5% of (frame, bird) flagged, and zoom/pan frames per second;
* 4-view step +-1 from the cache: key press to the last paint of all four
  views (p50 / p95), 960x540 barcode videos (proxy-like: H.264, GOP 10);
* 3D panel: render time per frame change;
* playback at 1x (29.97 fps): distinct frames shown per second in each view;
* first frame after start on the demo (``python -m app --demo --timing``),
  when the demo exists or ``--demo`` is given;
* the 1-minute load average before and after, since other jobs on a shared
  machine inflate every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]


def _pct(values, q):
    return float(np.percentile(np.asarray(values) * 1e3, q))


def bench_timeline(app, n_frames=36000, n_birds=10, flagged=0.05, repeats=15):
    from app.timeline_view import TimelineView
    from pop3d.state.session import Lanes

    rng = np.random.default_rng(0)
    kinds = ("flags", "gaps", "annotated", "verdicts")
    masks = np.zeros((n_birds * 4, n_frames), bool)
    masks[0::4] = rng.random((n_birds, n_frames)) < flagged
    masks[1::4] = rng.random((n_birds, n_frames)) < 0.01
    masks[2::4, ::600] = True
    lanes = Lanes(tuple(f"{b} {k}" for b in range(n_birds) for k in kinds),
                  np.repeat(np.arange(n_birds), 4), kinds * n_birds, masks)
    tl = TimelineView()
    tl.resize(1800, 400)
    tl.show()
    app.processEvents()
    full = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tl.set_lanes(lanes)
        tl.show_range(0, n_frames - 1)
        tl.repaint()
        full.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    n = 0
    for k in range(120):  # zoom in and out, then pan
        span = n_frames * (0.5 + 0.45 * np.cos(k / 10)) if k < 60 else 3000
        start = (k - 60) * 400 if k >= 60 else (n_frames - span) / 2
        tl.show_range(start, start + span)
        tl.repaint()
        n += 1
    fps = n / (time.perf_counter() - t0)
    tl.close()
    return {"timeline_full_redraw_ms_p50": _pct(full, 50), "timeline_full_redraw_ms_max": _pct(full, 100),
            "timeline_zoom_pan_fps": fps, "timeline_lanes": int(masks.shape[0]),
            "timeline_frames": n_frames, "timeline_flag_fraction": flagged}


def _paint_spy(view, stamps):
    item = view.image_item
    original = item.paint

    def paint(*a, **k):
        original(*a, **k)
        stamps[view.camera] = time.perf_counter()

    item.paint = paint


def bench_window(app, n_frames=300, size=(960, 540), steps=60):
    from PySide6 import QtCore
    from PySide6.QtTest import QTest

    import app_fixtures as af
    from app.main_window import MainWindow
    from pop3d.state.session import Session

    tmp = Path(tempfile.mkdtemp(prefix="bench_app_"))
    seq = af.make_fake_sequence(n_frames=n_frames, n_birds=3, size=size)
    from pop3d.video.testvideo import write_test_video

    seq.video_paths = [write_test_video(tmp / f"Cam{c + 1}.mp4", n_frames, size=size, gop=10,
                                        b_frames=False) for c in range(4)]
    session = Session(seq)
    win = MainWindow(session)
    win.resize(1800, 1000)
    win.show()
    win.activateWindow()

    def settle(frame, timeout=30.0):
        t0 = time.perf_counter()
        while not (session.playhead.frame == frame and win.is_settled()):
            app.processEvents()
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError(f"not settled on {frame}: {win.frames_shown()}")

    settle(0)
    stamps = {}
    for v in win.grid.views:
        _paint_spy(v, stamps)
    # let the views settle on their decode size, then fill the caches around frame 100
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.5:
        app.processEvents()
    session.playhead.frame = 100
    settle(100)
    for s in win.sources:
        s.worker.wait_idle(30)
    lat, scene_ms = [], []
    target = win.grid.views[0]
    for k in range(steps):
        forward = (k // 10) % 2 == 0
        key = QtCore.Qt.Key.Key_Right if forward else QtCore.Qt.Key.Key_Left
        expect = session.playhead.frame + (1 if forward else -1)
        stamps.clear()
        t0 = time.perf_counter()
        QTest.keyClick(target, key)
        while len(stamps) < 4 or not win.is_settled():
            app.processEvents()
            if time.perf_counter() - t0 > 10:
                raise TimeoutError("views did not repaint")
        assert session.playhead.frame == expect
        lat.append(max(stamps.values()) - t0)
        if win.scene is not None:
            t1 = time.perf_counter()
            win.scene.render_window.Render()
            scene_ms.append(time.perf_counter() - t1)
    decoded = win.sources[0].decoded_size
    play = _bench_playback(app, win, session)
    win.close()
    return {"step_from_cache_ms_p50": _pct(lat, 50), "step_from_cache_ms_p95": _pct(lat, 95),
            "step_video_size": f"{size[0]}x{size[1]}", "step_decoded_size": f"{decoded[0]}x{decoded[1]}",
            "steps": steps,
            "scene_render_ms_p50": _pct(scene_ms, 50) if scene_ms else None, **play}


def _bench_playback(app, win, session, seconds=4.0):
    """Play at 1x (29.97 fps) for ``seconds``: frames shown per second in each view."""
    shown = {v.camera: set() for v in win.grid.views}

    def record(cam, frame):
        shown[cam].add(frame)

    win.grid.frame_shown.connect(record)
    session.playhead.frame = 0
    win.transport.play(True)
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        app.processEvents()
    win.transport.play(False)
    elapsed = time.perf_counter() - t0
    win.grid.frame_shown.disconnect(record)
    fps = [len(f) / elapsed for f in shown.values()]
    return {"playback_1x_fps_per_view_min": min(fps), "playback_playhead_fps": session.playhead.frame / elapsed}


def bench_first_frame(demo: bool):
    cache = Path.home() / ".cache" / "pop3d" / "demo-v1" / "DONE"
    if not demo and not cache.exists():
        return {"first_video_frame_s": "skipped (no demo yet: run with --demo)"}
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run([sys.executable, "-m", "app", "--demo", "--timing", "--screenshot",
                            str(Path(d) / "shot.png")], cwd=REPO, capture_output=True, text=True,
                           timeout=600)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode or not lines:
        return {"first_video_frame_s": f"failed (rc {r.returncode}): {r.stderr[-300:]}"}
    return json.loads(lines[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--demo", action="store_true", help="also time the demo start (generates it if needed)")
    p.add_argument("--skip-window", action="store_true")
    args = p.parse_args(argv)
    from PySide6 import QtWidgets

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    out = {"load_average_1min_start": os.getloadavg()[0]}
    out.update(bench_timeline(app))
    if not args.skip_window:
        out.update(bench_window(app))
    out.update(bench_first_frame(args.demo))
    out["load_average_1min_end"] = os.getloadavg()[0]
    for k, v in out.items():
        print(f"{k:32s} {v:.2f}" if isinstance(v, float) else f"{k:32s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
