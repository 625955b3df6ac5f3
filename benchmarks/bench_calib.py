"""Accuracy and speed figures for calibration, sync and mo-cap import (prints a table).

Run: ``.venv/bin/python benchmarks/bench_calib.py [--quick]``

Uses the synthetic generators of the calibration tests (ChArUco renders through
an independent inverse-distortion path; clicks and flash trains from known
truth).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "calib")]  # the calibration tests' renderers

import test_calib_charuco as tc  # noqa: E402
import test_calib_extrinsics as te  # noqa: E402
import test_calib_sync as ts  # noqa: E402

from pop3d.calib import charuco, extrinsics, ledsync, swaps  # noqa: E402
from pop3d.mocap.vicon import read_vicon_csv, write_vicon_csv  # noqa: E402
from pop3d.mocap import MocapData  # noqa: E402


def bench_intrinsics(n_views: int) -> None:
    spec = tc.SPEC
    flat = tc.board_image(spec.board(), spec.squares_x, spec.squares_y, spec.square_mm)
    rv, tv = tc.board_poses(n_views, spec.squares_x, spec.squares_y, spec.square_mm, seed=11)
    rng = np.random.default_rng(2)
    with tempfile.TemporaryDirectory() as d:
        for i, (r, t) in enumerate(zip(rv, tv)):
            cv2.imwrite(f"{d}/v{i}.png", tc.render_view(flat, r, t, rng=rng))
        t0 = time.perf_counter()
        dets, size, _ = charuco.detect_source(d, spec)
        t1 = time.perf_counter()
        res = charuco.calibrate_intrinsics(dets, spec, size)
        t2 = time.perf_counter()
    K = tc.TRUE_K
    print(f"intrinsics  {len(res.used)} views 1280x720: fx err {100 * (res.K[0, 0] / K[0, 0] - 1):+.3f}%  "
          f"fy err {100 * (res.K[1, 1] / K[1, 1] - 1):+.3f}%  pp err "
          f"{np.hypot(res.K[0, 2] - K[0, 2], res.K[1, 2] - K[1, 2]):.2f} px  RMS {res.rms:.3f} px  "
          f"detect {1e3 * (t1 - t0) / n_views:.0f} ms/img  calibrate {t2 - t1:.2f} s")


def bench_extrinsics(n_seeds: int) -> None:
    true_c = -cv2.Rodrigues(te.RVEC)[0].T @ te.TVEC
    dc, da = [], []
    for seed in range(n_seeds):
        X, px = te._clicks(seed=100 + seed)
        res = extrinsics.solve_extrinsics(X, px, te.K, te.DIST, te.SIZE)
        dc.append(np.linalg.norm(res.center - true_c))
        da.append(te._angle_deg(res.rvec, te.RVEC))
    dc, da = np.array(dc), np.array(da)
    print(f"extrinsics  30 clicks, 1 px noise, 4K, {n_seeds} trials: centre err median {np.median(dc):.2f} mm, "
          f"95% {np.percentile(dc, 95):.2f}, max {dc.max():.2f} mm; angle err median {np.median(da):.4f} deg, "
          f"max {da.max():.4f} deg")


def bench_sync(n_seeds: int) -> None:
    errs, drifts, t_total = [], [], 0.0
    for seed in range(n_seeds):
        ts.M0 = 1234.37 + 7.31 * seed
        starts = ts.flash_starts(first_s=1.0 + 0.37 * seed)
        n = int(starts[-1] + 100)
        sig = ts.video_signal(starts[1:], n, seed=seed)
        frames = np.arange(1, int(ts.true_map(n)) + 1)
        count = ts.mocap_count(starts, frames)
        t0 = time.perf_counter()
        res = ledsync.synchronise(ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(count, frames),
                                  ts.FPS, ts.RATE, scorer=ts._scene(seed))
        t_total += time.perf_counter() - t0
        v = np.arange(int(starts[1]), n)
        errs.append(np.abs(res.a + res.b * v - ts.true_map(v)).max() / ts.RATE * 1e3)
        drifts.append(abs(res.b / ts.B - 1) * 1e6)
        assert res.shift == 1
    print(f"sync        10 min, 120 flashes, first missed, {n_seeds} offsets: max map err median "
          f"{np.median(errs):.2f} ms, max {np.max(errs):.2f} ms; drift err max {np.max(drifts):.1f} ppm; "
          f"{1e3 * t_total / n_seeds:.0f} ms per sync")


def bench_sync_locked(n_seeds: int) -> None:
    """Worst case: the LED is locked to the mo-cap clock, so its phase in the mo-cap frames never changes."""
    errs, warned = [], 0
    for seed in range(n_seeds):
        ts.M0 = 1234.37 + 0.097 * seed
        starts = (2.0 + np.arange(120) * 5.0 / (1 + ts.DRIFT)) * ts.FPS
        n = int(starts[-1] + 100)
        sig = ts.video_signal(starts, n, seed=seed)
        frames = np.arange(1, int(ts.true_map(n)) + 1)
        res = ledsync.synchronise(ledsync.detect_video_flashes(sig),
                                  ledsync.detect_mocap_flashes(ts.mocap_count(starts, frames), frames), ts.FPS, ts.RATE)
        v = np.arange(int(starts[0]), n)
        errs.append(np.abs(res.a + res.b * v - ts.true_map(v)).max() / ts.RATE * 1e3)
        warned += any("quantisation" in w for w in res.warnings)
    print(f"sync locked LED (phase fixed in mo-cap frames), {n_seeds} phases: max map err median "
          f"{np.median(errs):.2f} ms, max {np.max(errs):.2f} ms; warned in {warned}/{n_seeds}")


def bench_vicon(n_frames: int, n_markers: int) -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(0, 1000, (n_frames, n_markers, 3))
    pts[rng.random((n_frames, n_markers)) < 0.05] = np.nan
    m = MocapData([f"s:m{i}" for i in range(n_markers)], pts, np.arange(1, n_frames + 1), 100.0)
    with tempfile.TemporaryDirectory() as d:
        p = write_vicon_csv(Path(d) / "t.csv", m, extra_sections=True)
        t0 = time.perf_counter()
        back = read_vicon_csv(p)
        dt = time.perf_counter() - t0
        mb = p.stat().st_size / 1e6
    assert back.points.shape == pts.shape
    print(f"vicon csv   {n_frames} frames x {n_markers} markers ({mb:.0f} MB): read {dt:.2f} s")


def bench_swaps(n_frames: int) -> None:
    tmpl = np.array([[0, 0, 0], [23.4, 0, 0], [6, 35, 0], [15, 12, 22.0]])
    rng = np.random.default_rng(1)
    pts = tmpl[None] + rng.normal(0, 0.3, (n_frames, 4, 3)) + rng.normal(0, 100, (n_frames, 1, 3))
    t0 = time.perf_counter()
    swaps.best_labelling(pts, tmpl - tmpl.mean(0))
    print(f"swaps       {n_frames} frames, one 4-marker body: {time.perf_counter() - t0:.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer views/seeds")
    q = ap.parse_args().quick
    bench_intrinsics(10 if q else 20)
    bench_extrinsics(20 if q else 200)
    bench_sync(3 if q else 10)
    bench_sync_locked(3 if q else 10)
    bench_vicon(6000 if q else 60000, 40)
    bench_swaps(6000 if q else 60000)


if __name__ == "__main__":
    main()
