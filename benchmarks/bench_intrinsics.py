"""Intrinsics of the synth cameras from their rendered ChArUco views: fx / cx / cy errors per camera (prints a table).

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_intrinsics.py [--resolutions 1280x720,1920x1080,3840x2160]
[--seeds 1,2] [--views 30]``

For each resolution and seed the four cameras of ``pop3d synth`` (``pop3d.synth.rig.make_rig``) get ``--views``
board views rendered with their true lens, exactly as ``pop3d synth --raw`` writes them
(``pop3d.synth.raw.write_board_views``); ``pop3d.calib.charuco`` detects and calibrates them as
``pop3d assemble`` and ``pop3d calibrate intrinsics`` do. Goal (issue 21): fx within 0.1 %, principal point
within 1 px. A 3840x2160 camera takes about a minute to render and calibrate on an idle core.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pop3d.calib import charuco  # noqa: E402
from pop3d.synth.raw import write_board_views  # noqa: E402
from pop3d.synth.rig import make_rig  # noqa: E402


def _camera_row(cam, spec, n_views: int, rng, folder: Path) -> dict:
    """Render, detect and calibrate one camera; its errors against the true K."""
    t0 = time.perf_counter()
    write_board_views(folder, cam, spec, n_views, rng)
    dets, size, _ = charuco.detect_source(folder, spec)
    res = charuco.calibrate_intrinsics(dets, spec, size, source=folder)
    K = cam.K
    dcx, dcy = res.K[0, 2] - K[0, 2], res.K[1, 2] - K[1, 2]
    return {"camera": cam.name, "fx_pct": 100 * (res.K[0, 0] / K[0, 0] - 1), "fy_pct": 100 * (res.K[1, 1] / K[1, 1] - 1),
            "cx_px": dcx, "cy_px": dcy, "pp_px": float(np.hypot(dcx, dcy)), "rms_px": res.rms,
            "views": len(res.used), "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolutions", default="1280x720,1920x1080,3840x2160")
    ap.add_argument("--seeds", default="1,2", help="rig and view seeds, comma-separated")
    ap.add_argument("--views", type=int, default=30, help="board views per camera (synth --raw writes 30)")
    a = ap.parse_args()
    spec = charuco.BoardSpec()
    print(f"{'size':>9} {'seed':>5} camera  fx_pct   fy_pct   cx_px   cy_px   pp_px  rms_px views    s")
    worst: dict[str, list[float]] = {}
    for text in a.resolutions.split(","):
        size = tuple(int(v) for v in text.lower().split("x"))
        for seed in (int(s) for s in a.seeds.split(",")):
            cams = make_rig(np.random.default_rng(seed), size)
            rng = np.random.default_rng(np.random.SeedSequence([seed, 21]))
            for cam in cams:
                with tempfile.TemporaryDirectory() as d:
                    r = _camera_row(cam, spec, a.views, rng, Path(d))
                print(f"{text:>9} {seed:5d} {r['camera']:6} {r['fx_pct']:+7.3f}% {r['fy_pct']:+7.3f}% {r['cx_px']:+7.2f} "
                      f"{r['cy_px']:+7.2f} {r['pp_px']:7.2f} {r['rms_px']:7.3f} {r['views']:5d} {r['seconds']:4.0f}",
                      flush=True)
                w = worst.setdefault(text, [0.0, 0.0, 0])
                w[0], w[1] = max(w[0], abs(r["fx_pct"])), max(w[1], r["pp_px"])
                w[2] += int(r["pp_px"] <= 1.0 and abs(r["fx_pct"]) <= 0.1)
    for text, (fx, pp, ok) in worst.items():
        n = len(a.seeds.split(",")) * 4
        print(f"{text}: fx within {fx:.3f} %, principal point within {pp:.2f} px; {ok} of {n} cameras meet "
              f"0.1 % / 1 px")


if __name__ == "__main__":
    main()
