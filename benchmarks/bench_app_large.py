"""The app on the paper's largest sequence (issue 15): open to the first frame, time and memory.

Opens a 36,000-frame, 10-bird sequence (``pop3d synth --birds 10 --seconds 1200 --no-video``,
made once into ``--data`` when missing) in a fresh ``pop3d-app`` process, the way
``pop3d-app PATH`` does (``Session.open(..., background=True)``, ``app.__main__.build_window``;
``--mode blocking``: every table read before the window, as before issue 15; ``--mode both``
runs one after the other), and prints, in seconds since the process started and in MiB:

* ``imports_s``: Qt, pyqtgraph and the app imported;
* ``read_sequence_s``: ``pop3d.read_sequence`` (background: ``tables="none"``; blocking: all tables);
* ``session_rest_s``: the rest of ``Session.open`` (background: the first rows of each table and
  the loader started; workspace: flags, propagation);
* ``window_s``: ``build_window`` (views, timeline, tools; the 3D panel is deferred);
* ``first_frame_s``: every video view shows the first frame with its keypoints drawn (target <= 5 s);
* ``tables_loaded_s``: every table has landed (background; after ``pop3d run`` no table is
  read, but the memory-mapped propagation file's CRC-32 is checked on the loader thread:
  ``propagation_checked_s``, ``propagation_damaged`` None when it passed);
* ``all_panels_s``: the deferred 3D panel has rendered it too (built at ``scene_built_s``), with
  ``gui_tick_gap_ms_*``: the largest gaps between the ticks of a 20 ms GUI timer from the
  first frame until then (how long the window froze) and when the longest began;
* ``timeline_redraw_ms_p50/p95``: 40 zooms and pans of the window's timeline (target <= 50 ms);
* ``rss_*_mib`` after each step and ``peak_rss_mib`` (VmHWM; target < 2.5 GB = 2384 MiB), with
  ``peak_rss_at_s`` when it was reached (sampled every 50 ms);
* ``review_list_s``: the Review dock listing QA flags on 5% of the (frame, bird) pairs
  (18,000 at 36k frames x 10 birds), as after ``pop3d qa``.

``--cold``: before each run every file of the sequence and the workspace is dropped from the page
cache (``os.posix_fadvise(..., POSIX_FADV_DONTNEED)``; no root needed), as on the first open after
``pop3d run`` wrote elsewhere or after a reboot; the count of files and bytes dropped is printed
(``fincore FILE`` shows 0 pages resident after it). In a virtual machine the host may still
cache the disk: there a dropped 135 MB table read back at about 1 GB/s.

Run under X (``xvfb-run -a -s '-screen 0 1920x1080x24'``). Report the load average printed
with it: on a shared 2-core machine every figure grows with the other jobs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, os, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {repo!r})
out = {{}}

def rss():
    fields = dict(l.split(":", 1) for l in open("/proc/self/status") if l.startswith(("VmRSS", "VmHWM")))
    return {{k: int(v.split()[0]) / 1024 for k, v in fields.items()}}

_peak = [0.0, 0.0]
def _watch():  # when the resident size peaks (VmHWM says how high, not when)
    import threading
    def run():
        while True:
            r = rss()["VmRSS"]
            if r > _peak[0]:
                _peak[0], _peak[1] = r, time.perf_counter() - t0
            time.sleep(0.05)
    threading.Thread(target=run, daemon=True).start()
_watch()

def mark(name):
    out[name + "_s"] = round(time.perf_counter() - t0, 3)
    out["rss_" + name + "_mib"] = round(rss()["VmRSS"], 1)

from app.gl_check import configure_vtk
vtk_ok, reason = configure_vtk()
from PySide6 import QtCore, QtWidgets
app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(["pop3d-app"])
import pyqtgraph  # noqa: F401
import numpy as np
from app.__main__ import build_window
from pop3d.state.session import Session
import pop3d
read = pop3d.read_sequence  # imports pop3d.io (pandas) too
mark("imports")
split = {{}}
def timed_read(*a, **k):
    t = time.perf_counter()
    try:
        return read(*a, **k)
    finally:
        split["read"] = time.perf_counter() - t
pop3d.read_sequence = timed_read
t = time.perf_counter()
background = {mode!r} == "background"
session = Session.open({path!r}, workspace={workspace!r}, predictions=False, background=background,
                       start_loading=False)
out["mode"] = {mode!r}
out["read_sequence_s"] = round(split["read"], 3)
out["session_rest_s"] = round(time.perf_counter() - t - split["read"], 3)
out["frames"], out["birds"] = int(session.n_frames), len(session.birds)
mark("session")
win = build_window(session, (1800, 1000), 0, vtk_ok, reason)
mark("window")
scene_built = []
win.scene_ready.connect(lambda _s: scene_built.append(time.perf_counter()))
deadline = time.perf_counter() + {timeout}
ticks = []
tick = QtCore.QTimer()
tick.setInterval(20)
tick.timeout.connect(lambda: ticks.append(time.perf_counter()))
view = win.grid.views[0]
while not (win.grid.all_shown(0) and len(view.overlay_points("keypoints"))) and time.perf_counter() < deadline:
    app.processEvents()
mark("first_frame")
tick.start()
out["first_frame_keypoints_drawn"] = int(len(view.overlay_points("keypoints")))
redraw = []
checked = []
def note_checked():
    state = session.loading
    if not checked and state is not None and not state.checking:
        checked.append(time.perf_counter())
while win.tables_loading() and time.perf_counter() < deadline:
    app.processEvents()
    note_checked()
mark("tables_loaded")
out["tables_read"] = session.loading.total if session.loading is not None else "all, before the window"
while not win.is_settled() and time.perf_counter() < deadline:
    app.processEvents()
    note_checked()
mark("all_panels")
tick.stop()
state = session.loading
if state is not None and session.loader.checks:  # the propagation's CRC-32 (memory-mapped, checked after the frame)
    out["propagation_checked_s"] = round(checked[0] - t0, 2) if checked else None
    out["propagation_damaged"] = state.damaged
if out["all_panels_s"] > out["first_frame_s"]:  # the GUI thread's responsiveness from the first frame until every
    ticks = [t0 + out["first_frame_s"]] + ticks + [t0 + out["all_panels_s"]]  # panel is drawn (no tick: frozen)
    gaps = np.diff(ticks) * 1e3
    out["gui_tick_gap_ms_p95"] = round(float(np.percentile(gaps, 95)), 1)
    out["gui_tick_gap_ms_max"] = round(float(gaps.max()), 1)
    out["gui_tick_gap_max_at_s"] = round(ticks[int(np.argmax(gaps))] - t0, 2)  # when the longest began
out["scene_built_s"] = round(scene_built[0] - t0, 2) if scene_built else None
n = session.n_frames
tl = win.timeline
for k in range(40):  # zoom in and out around the middle, then pan (as benchmarks/bench_timeline.py)
    span = n * (0.5 + 0.45 * np.cos(k / 6)) if k < 20 else 3000
    start = (k - 20) * (n // 40) if k >= 20 else (n - span) / 2
    t = time.perf_counter()
    tl.show_range(start, start + span)
    tl.repaint()
    redraw.append((time.perf_counter() - t) * 1e3)
out["timeline_redraw_ms_p50"] = round(float(np.percentile(redraw, 50)), 1)
out["timeline_redraw_ms_p95"] = round(float(np.percentile(redraw, 95)), 1)
from pop3d.state.session import Flags
rng = np.random.default_rng(0)
f, b = np.nonzero(rng.random((session.n_frames, len(session.birds))) < {flag_share})
n = len(f)
session.set_flags(Flags(f.astype(np.int64), b.astype(np.int64), np.full(n, -1, np.int64),
                        np.array(["gesd"] * n, object), rng.random(n)))
t = time.perf_counter() + 2
while time.perf_counter() < t:  # the panels redraw for the new flags first
    app.processEvents()
t = time.perf_counter()
win.tools.review_panel.reload()
out["review_flags"] = n
out["review_list_s"] = round(time.perf_counter() - t, 3)
out["peak_rss_mib"] = round(rss()["VmHWM"], 1)
out["peak_rss_at_s"] = round(_peak[1], 2)
win.close()
print("RESULT " + json.dumps(out))
"""


def ensure_sequence(data: Path, birds: int, seconds: float) -> Path:
    """The sequence folder under ``data``, synthesised (no video) when missing."""
    from pop3d.io.dataset import resolve_sequence_dir

    done = data / "DONE"
    if not done.exists():
        cmd = [sys.executable, "-m", "pop3d", "synth", str(data), "--birds", str(birds), "--seconds",
               str(seconds), "--no-video", "--no-progress"]
        print("making the sequence:", " ".join(cmd), file=sys.stderr)
        subprocess.run(cmd, check=True, cwd=REPO)
        done.write_text("ok\n")
    return resolve_sequence_dir(data)


def drop_from_cache(*folders: Path) -> tuple[int, int]:
    """Drop every file under ``folders`` from the page cache (``POSIX_FADV_DONTNEED``); (files, bytes).
    (Dirty pages stay: the benchmark's inputs are written long before it runs.)"""
    files = nbytes = 0
    seen: set = set()
    for folder in folders:
        for p in sorted(Path(folder).rglob("*")):
            if not p.is_file() or p.stat().st_ino in seen:
                continue
            seen.add(p.stat().st_ino)
            fd = os.open(p, os.O_RDONLY)
            try:
                os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
            finally:
                os.close(fd)
            files, nbytes = files + 1, nbytes + p.stat().st_size
    return files, nbytes


def run_app(seq: Path, timeout: float = 300.0, flag_share: float = 0.05, mode: str = "background",
            workspace: Path | None = None) -> dict:
    """Open ``seq`` in a fresh app process (``mode``: "background" as ``pop3d-app`` does, or
    "blocking": every table read before the window); the figures it printed."""
    code = _CHILD.format(repo=str(REPO), path=str(seq), timeout=timeout, flag_share=flag_share, mode=mode,
                         workspace=None if workspace is None else str(workspace))
    env = dict(os.environ, POP3D_NONINTERACTIVE="1")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout + 60, check=False,
                       cwd=REPO, env=env)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    if r.returncode or not lines:
        raise RuntimeError(f"app run failed (rc {r.returncode}): {r.stderr[-2000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=Path(tempfile.gettempdir()) / "pop3d-bench-app-large",
                   help="dataset root of the large sequence (made once when missing)")
    p.add_argument("--sequence", type=Path, default=None, help="open this sequence instead")
    p.add_argument("--birds", type=int, default=10)
    p.add_argument("--seconds", type=float, default=1200.0, help="1200 s = 35,964 frames at 29.97 fps")
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--mode", choices=("background", "blocking", "both"), default="background",
                   help="open as pop3d-app does (tables in the background), read every table first, or both")
    p.add_argument("--workspace", type=Path, default=None,
                   help="workspace folder (default the sequence's POP3DAP_Data; an empty folder: the published "
                        "tables are shown, as before 'pop3d run', so they are all loaded)")
    p.add_argument("--cold", action="store_true",
                   help="drop the sequence's and the workspace's files from the page cache before each run")
    args = p.parse_args(argv)
    seq = args.sequence or ensure_sequence(args.data, args.birds, args.seconds)
    modes = ("blocking", "background") if args.mode == "both" else (args.mode,)
    for k, mode in ((k, m) for k in range(args.repeat) for m in modes):
        if args.cold:
            n, size = drop_from_cache(*{seq, args.workspace or seq / "POP3DAP_Data"})
            print(f"cold: dropped {n} files ({size / 2**20:.0f} MiB) of the sequence and workspace from the page cache")
        load0 = os.getloadavg()[0]
        res = run_app(seq, mode=mode, workspace=args.workspace)
        res = {"run": k, "load_average_1min_start": load0, **res, "load_average_1min_end": os.getloadavg()[0]}
        for key, v in res.items():
            print(f"{key:28s} {v:.2f}" if isinstance(v, float) else f"{key:28s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
