"""Figures of the video overlays (printed, never asserted): what one video view costs per frame.

* overlays refilled for a new frame (keypoints, markers, skeleton, boxes, ID label placement) in one
  450x260 view of a 3-bird sequence, and the same with the view painted (``grab``);
* ID label placement alone (:func:`pop3d.labels_layout.place_labels`) for 3 and 12 boxes.

Run (needs a display)::

    xvfb-run -a -s '-screen 0 1920x1080x24' .venv/bin/python benchmarks/bench_overlays.py
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]


def _ms(samples) -> str:
    s = sorted(samples)
    return f"median {statistics.median(s) * 1e3:.2f} ms, p95 {s[int(0.95 * (len(s) - 1))] * 1e3:.2f} ms (n={len(s)})"


def _time(fn, n: int) -> list[float]:
    out = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        out.append(time.perf_counter() - t0)
    return out


def main() -> int:
    from pop3d.synth.builder import walking_sequence
    from PySide6 import QtWidgets

    from app.video_view import VideoView
    from pop3d.labels_layout import place_labels
    from pop3d.state.session import Session

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    session = Session(walking_sequence(n_frames=60, n_birds=3))
    view = VideoView(session, 0)
    view.resize(450, 260)
    view.show()
    app.processEvents()
    print(f"load average {os.getloadavg()[0]:.1f} (2 cores)")
    print("overlays of one view, new frame:", _ms(_time(lambda i: view._draw_overlays(i % 60), 400)))
    print("  ... and painted:", _ms(_time(lambda i: (view._draw_overlays(i % 60), view.grab()), 300)))
    rng = np.random.default_rng(0)
    for n in (3, 12):
        boxes = np.concatenate([rng.uniform(0, 400, (n, 2)), rng.uniform(30, 90, (n, 2))], 1)
        sizes = np.full((n, 2), (60.0, 15.0))
        samples = _time(lambda i, boxes=boxes, sizes=sizes: place_labels(boxes, sizes, bounds=(0, 0, 450, 260)), 300)
        print(f"place_labels, {n} boxes:", _ms(samples))
    view.detach()
    return 0


if __name__ == "__main__":
    sys.exit(main())
