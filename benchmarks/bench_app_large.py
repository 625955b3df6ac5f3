"""The app on the paper's largest sequence (issue 15): open to the first frame, time and memory.

Opens a 36,000-frame, 10-bird sequence (``pop3d synth --birds 10 --seconds 1200 --no-video``,
made once into ``--data`` when missing) in a fresh ``pop3d-app`` process, the way
``pop3d-app PATH`` does (``app.__main__.build_window``), and prints, in seconds since the
process started and in MiB:

* ``imports_s``: Qt, pyqtgraph and the app imported;
* ``read_sequence_s``: ``pop3d.read_sequence`` (the published CSVs: pop3d/io);
* ``session_rest_s``: the rest of ``Session.open`` (workspace: flags, propagation);
* ``window_s``: ``build_window`` (views, timeline, tools; the 3D panel is deferred);
* ``first_frame_s``: every video view shows the first frame (target <= 5 s);
* ``all_panels_s``: the deferred 3D panel has rendered it too;
* ``rss_*_mib`` after each step and ``peak_rss_mib`` (VmHWM; target < 2.5 GB = 2384 MiB);
* ``review_list_s``: the Review dock listing QA flags on 5% of the (frame, bird) pairs
  (18,000 at 36k frames x 10 birds), as after ``pop3d qa``.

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

def mark(name):
    out[name + "_s"] = round(time.perf_counter() - t0, 3)
    out["rss_" + name + "_mib"] = round(rss()["VmRSS"], 1)

from app.gl_check import configure_vtk
vtk_ok, reason = configure_vtk()
from PySide6 import QtCore, QtWidgets
app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(["pop3d-app"])
import pyqtgraph  # noqa: F401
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
session = Session.open({path!r}, predictions=False)
out["read_sequence_s"] = round(split["read"], 3)
out["session_rest_s"] = round(time.perf_counter() - t - split["read"], 3)
out["frames"], out["birds"] = int(session.n_frames), len(session.birds)
mark("session")
win = build_window(session, (1800, 1000), 0, vtk_ok, reason)
mark("window")
deadline = time.perf_counter() + {timeout}
while not win.grid.all_shown(0) and time.perf_counter() < deadline:
    app.processEvents()
mark("first_frame")
while not win.is_settled() and time.perf_counter() < deadline:
    app.processEvents()
mark("all_panels")
import numpy as np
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


def run_app(seq: Path, timeout: float = 300.0, flag_share: float = 0.05) -> dict:
    """Open ``seq`` in a fresh app process; the figures it printed."""
    code = _CHILD.format(repo=str(REPO), path=str(seq), timeout=timeout, flag_share=flag_share)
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
    args = p.parse_args(argv)
    seq = args.sequence or ensure_sequence(args.data, args.birds, args.seconds)
    for k in range(args.repeat):
        load0 = os.getloadavg()[0]
        res = run_app(seq)
        res = {"run": k, "load_average_1min_start": load0, **res, "load_average_1min_end": os.getloadavg()[0]}
        for key, v in res.items():
            print(f"{key:28s} {v:.2f}" if isinstance(v, float) else f"{key:28s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
