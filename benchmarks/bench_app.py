"""Benchmarks of the desktop app (prints figures; never a timed test).

Run under a real X server, as CI does::

    xvfb-run -a -s '-screen 0 1920x1080x24' .venv/bin/python benchmarks/bench_app.py

Figures:

* timeline: full redraw (new lanes + repaint) of 36,000 frames x 10 birds with
  5% of (frame, bird) flagged, and zoom/pan frames per second;
* 4-view step +-1 from the cache, 200 steps: key press to the first paint of the
  new frame in the last of the four views (p50 / p95 wall ms, and the GUI thread's
  CPU ms per step, which other jobs on a shared machine inflate much less),
  960x540 barcode videos (proxy-like: H.264, GOP 10, no B-frames);
* 3D panel: render time per frame change;
* playback at 1x (29.97 fps): distinct frames shown per second in each view;
* first frame after start on the demo (``python -m app --demo --timing``),
  when the demo exists or ``--demo`` is given;
* the 1-minute load average before and after, since other jobs on a shared
  machine inflate every figure.

``--busy 2`` runs the window figures a second time with two CPU-bound processes
beside it (the "loaded" figures of issue 18); the first pass is "idle" only if the
load average says the machine was idle.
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


def _paint_spy(view, stamps, expect):
    """Stamp the first paint of each view's image once it shows frame ``expect[0]``."""
    item = view.image_item
    original = item.paint

    def paint(*a, **k):
        original(*a, **k)
        if view.shown_frame == expect[0] and view.camera not in stamps:
            stamps[view.camera] = time.perf_counter()

    item.paint = paint


class CpuSplit:
    """GUI-thread CPU time spent in the panels' handlers, by panel (patched on the classes).

    ``views``: the four views' frame handlers (image + overlays); ``paint``: their paint
    events; ``scene``: the 3D panel's deferred render; ``timeline`` / ``transport``: their
    frame handlers. The rest of a step is Qt's event loop, the window and the key press.
    """

    def __init__(self):
        from app.scene_panel import ScenePanel
        from app.timeline_view import TimelineView
        from app.transport_bar import TransportBar
        from app.video_view import VideoView

        self.ms = {}
        self._patched = []
        for name, cls, meth in (("views", VideoView, "_on_frame_changed"), ("paint", VideoView, "paintEvent"),
                                ("scene", ScenePanel, "_deferred_render"),
                                ("timeline", TimelineView, "_on_frame_changed"),
                                ("transport", TransportBar, "_on_frame_changed")):
            self._wrap(name, cls, meth)

    def _wrap(self, name, cls, meth):
        original = getattr(cls, meth)
        ms = self.ms

        def timed(*a, **k):
            c0 = time.thread_time()
            try:
                return original(*a, **k)
            finally:
                ms[name] = ms.get(name, 0.0) + (time.thread_time() - c0) * 1e3

        setattr(cls, meth, timed)
        self._patched.append((cls, meth, original))

    def take(self) -> dict:
        out = dict(self.ms)
        self.ms.clear()  # the wrappers hold this dict
        return out

    def restore(self) -> None:
        for cls, meth, original in self._patched:
            setattr(cls, meth, original)


def make_videos(folder: Path, n_frames=300, size=(960, 540)) -> list:
    """Four proxy-like barcode videos (H.264, GOP 10, no B-frames), reused between runs."""
    from pop3d.video.testvideo import write_test_video

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for c in range(4):
        p = folder / f"Cam{c + 1}-{n_frames}-{size[0]}x{size[1]}.mp4"
        if not p.exists():
            write_test_video(p, n_frames, size=size, gop=10, b_frames=False)
        out.append(p)
    return out


def bench_window(app, videos, n_frames=300, size=(960, 540), steps=200, scene_play_interval_ms=None):
    from pop3d.synth.builder import walking_sequence
    from PySide6 import QtCore
    from PySide6.QtTest import QTest

    from app.main_window import MainWindow
    from pop3d.state.session import Session

    seq = walking_sequence(n_frames=n_frames, n_birds=3, size=size)
    seq.video_paths = list(videos)
    session = Session(seq)
    split = CpuSplit()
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
    stamps, expect = {}, [-1]
    for v in win.grid.views:
        _paint_spy(v, stamps, expect)
    # let the views settle on their decode size, then fill the caches around frame 100
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.5:
        app.processEvents()
    session.playhead.frame = 100
    settle(100)
    for s in win.sources:
        s.worker.wait_idle(30)
    lat, cpu, scene_ms, parts = [], [], [], {}
    target = win.grid.views[0]
    for k in range(steps):
        forward = (k // 10) % 2 == 0
        key = QtCore.Qt.Key.Key_Right if forward else QtCore.Qt.Key.Key_Left
        expect[0] = session.playhead.frame + (1 if forward else -1)
        stamps.clear()
        t0, c0 = time.perf_counter(), time.thread_time()
        QTest.keyClick(target, key)
        while len(stamps) < 4:
            app.processEvents()
            if time.perf_counter() - t0 > 10:
                raise TimeoutError("views did not repaint")
        lat.append(max(stamps.values()) - t0)
        cpu.append(time.thread_time() - c0)
        for name, v in split.take().items():  # CPU up to the last view's paint, by panel
            parts[f"in_step_{name}"] = parts.get(f"in_step_{name}", 0.0) + v
        assert session.playhead.frame == expect[0]
        while not win.is_settled():  # the 3D panel and the timeline follow before the next key
            app.processEvents()
            if time.perf_counter() - t0 > 10:
                raise TimeoutError(f"not settled: {win.frames_shown()}")
        for name, v in split.take().items():  # CPU after the last paint (e.g. the 3D panel)
            parts[f"after_{name}"] = parts.get(f"after_{name}", 0.0) + v
        if k % 10 == 0 and getattr(win.scene, "paints_outside_qt", False):
            t1 = time.perf_counter()
            win.scene.render_window.Render()
            scene_ms.append(time.perf_counter() - t1)
    decoded = win.sources[0].decoded_size
    play = _bench_playback(app, win, session, split)
    if scene_play_interval_ms is not None and hasattr(win.scene, "min_interval_ms"):
        # experiment: the 3D panel at another render interval while playing (100 = before the app's 500)
        more = _bench_playback(app, win, session, split, scene_interval_ms=scene_play_interval_ms)
        play.update({f"scene_every_{scene_play_interval_ms:.0f}ms_{k}": v for k, v in more.items()})
    win.close()
    split.restore()
    parts = {f"gui_cpu_ms_per_step_{k}": v / steps for k, v in sorted(parts.items())}
    return {"step_ms_p50": _pct(lat, 50), "step_ms_p95": _pct(lat, 95),
            "step_gui_cpu_ms_p50": _pct(cpu, 50), "step_gui_cpu_ms_p95": _pct(cpu, 95),
            "step_video_size": f"{size[0]}x{size[1]}", "step_decoded_size": f"{decoded[0]}x{decoded[1]}",
            "steps": steps,
            "scene_render_ms_p50": _pct(scene_ms, 50) if scene_ms else None, **parts, **play}


def _bench_playback(app, win, session, split, seconds=4.0, scene_interval_ms=None):
    """Play at 1x (29.97 fps) for ``seconds``: frames shown per second in each view,
    and where the CPU went (GUI thread by panel, whole process), in ms per second."""
    shown = {v.camera: set() for v in win.grid.views}

    def record(cam, frame):
        shown[cam].add(frame)

    win.grid.frame_shown.connect(record)
    session.playhead.frame = 0
    settle_until = time.perf_counter() + 2.0
    while not win.is_settled() and time.perf_counter() < settle_until:
        app.processEvents()
    split.take()
    win.transport.play(True)
    if scene_interval_ms is not None:  # after play(), which sets the app's own interval
        win.scene.min_interval_ms = scene_interval_ms
    t0, c0, p0 = time.perf_counter(), time.thread_time(), os.times()
    while time.perf_counter() - t0 < seconds:
        app.processEvents()
    win.transport.play(False)
    elapsed = time.perf_counter() - t0
    gui, p1 = time.thread_time() - c0, os.times()
    proc = p1.user + p1.system - p0.user - p0.system
    parts = {f"playback_gui_cpu_ms_per_s_{k}": v / elapsed for k, v in sorted(split.take().items())}
    win.grid.frame_shown.disconnect(record)
    fps = [len(f) / elapsed for f in shown.values()]
    return {"playback_1x_fps_per_view_min": min(fps), "playback_1x_fps_per_view_max": max(fps),
            "playback_playhead_fps": session.playhead.frame / elapsed,
            "playback_gui_cpu_ms_per_s": gui / elapsed * 1e3, "playback_process_cpu_ms_per_s": proc / elapsed * 1e3,
            **parts}


def bench_first_frame(demo: bool):
    from app.__main__ import DEMO_VERSION, demo_ready

    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pop3d" / DEMO_VERSION
    if not demo and not demo_ready(cache):
        return {"first_video_frame_s": "skipped (no demo yet: run with --demo)"}
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run([sys.executable, "-m", "app", "--demo", "--timing", "--screenshot",
                            str(Path(d) / "shot.png")], cwd=REPO, capture_output=True, text=True,
                           timeout=600, check=False)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode or not lines:
        return {"first_video_frame_s": f"failed (rc {r.returncode}): {r.stderr[-300:]}"}
    return json.loads(lines[-1])


def bench_crops(folder: Path, size=(3840, 2160), n_frames=60, gop=30) -> dict:
    """Full-resolution review crops from an original (4K, GOP 30): cold request, prefetch, arrival."""
    from pop3d.video.crops import CropPrefetcher
    from pop3d.video.testvideo import write_test_video

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"orig-{size[0]}x{size[1]}-g{gop}-{n_frames}.mp4"
    if not path.exists():
        write_test_video(path, n_frames, size=size, gop=gop)
    box = (size[0] * 0.45, size[1] * 0.4, size[0] * 0.06, size[1] * 0.1)
    got = []
    p = CropPrefetcher([path], on_crop=got.append, threads="auto")
    try:
        t0 = time.perf_counter()
        p.request(0, n_frames - 2, box)  # the index is loaded and the file opened on first use
        p.wait_idle(120)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        p.request(0, gop - 2, box)  # a seek back and a GOP decoded
        p.wait_idle(120)
        cold = time.perf_counter() - t0
        flags = [(0, f, box) for f in (5, 20, 35, 50)]
        t0 = time.perf_counter()
        p.prefetch(flags)
        p.wait_idle(300)
        fill = time.perf_counter() - t0
        t0 = time.perf_counter()
        hit = p.request(0, 35, box)
        arrive = time.perf_counter() - t0
    finally:
        p.close()
    return {"crop_video": f"{size[0]}x{size[1]} GOP {gop}", "crop_first_request_s": first,
            "crop_cold_request_s": cold, "crop_prefetch_4_flags_s": fill,
            "crop_arrival_at_prefetched_flag_ms": arrive * 1e3 if hit is not None else "miss",
            "crop_px": f"{got[-1].width}x{got[-1].height}" if got else "none"}


def busy_processes(n: int) -> list:
    """Start ``n`` CPU-bound Python processes (the "loaded" condition); stop them with :func:`stop`."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def stop(procs) -> None:
    for pr in procs:
        pr.kill()
        pr.wait()


def _window_pass(app, videos, steps, label, busy=0, scene_play_interval_ms=None):
    procs = busy_processes(busy)
    try:
        time.sleep(1.0 if busy else 0.0)
        out = {"load_average_1min": os.getloadavg()[0], "busy_processes": busy}
        out.update(bench_window(app, videos, steps=steps, scene_play_interval_ms=scene_play_interval_ms))
    finally:
        stop(procs)
    return {f"{label}_{k}": v for k, v in out.items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--demo", action="store_true", help="also time the demo start (generates it if needed)")
    p.add_argument("--skip-window", action="store_true")
    p.add_argument("--skip-timeline", action="store_true")
    p.add_argument("--steps", type=int, default=200, help="key presses timed (default 200)")
    p.add_argument("--busy", type=int, default=0,
                   help="also run the window figures with this many busy processes beside it (issue 18: 2)")
    p.add_argument("--scene-play-interval", type=float, default=None, metavar="MS",
                   help="also play with the 3D panel rendering at most every MS ms (the app: 500 while "
                        "playing; 100 was the interval before)")
    p.add_argument("--crops", action="store_true", help="also time full-resolution review crops from a 4K original")
    p.add_argument("--videos", type=Path, default=Path(tempfile.gettempdir()) / "pop3d-bench-app",
                   help="where the test videos are made once and reused")
    args = p.parse_args(argv)
    from PySide6 import QtWidgets

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    out = {"load_average_1min_start": os.getloadavg()[0], "cpu_count": os.cpu_count()}
    if not args.skip_timeline:
        out.update(bench_timeline(app))
    if not args.skip_window:
        videos = make_videos(args.videos)
        out.update(_window_pass(app, videos, args.steps, "plain", 0, args.scene_play_interval))
        if args.busy:
            out.update(_window_pass(app, videos, args.steps, "loaded", args.busy, args.scene_play_interval))
    if args.crops:
        out.update(bench_crops(args.videos))
    out.update(bench_first_frame(args.demo))
    out["load_average_1min_end"] = os.getloadavg()[0]
    for k, v in out.items():
        print(f"{k:40s} {v:.2f}" if isinstance(v, float) else f"{k:40s} {v}")
    return 0


if __name__ == "__main__":
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # leave without interpreter finalisation: Qt and VTK objects garbage-collected while Python
    # shuts down abort the process ("PyThreadState_Get: ... GIL is released") after the figures
    os._exit(rc)
