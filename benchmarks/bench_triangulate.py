"""Default ``pop3d.triangulate`` (refinement + robust view rejection): old vs new, same points.

    python benchmarks/bench_triangulate.py [--points 100000] [--outliers 0.02] [--repeat 3]
                                           [--baseline e3d996d]

Draws N random arena points, projects them into the 4-camera 4K rig of the tests
(``tests/pipeline_rig.py``: ``cv2.projectPoints``, distortion) and adds 1 px Gaussian
noise. Two sets are triangulated:

* ``clean``: every point in 4 views (the issue's figure: 100k points x 4 views);
* ``outliers``: the same, with one view of ``--outliers`` of the points moved by
  15-60 px (robust rejection has work to do) and one view of 1% of the points missing.

The baseline is ``pop3d/pipeline/triangulate.py`` and ``pop3d/lens.py`` as of git
revision ``--baseline`` (the commit before the vectorised Gauss-Newton), loaded from
git into a private module, so both run on the same machine, on the same points, in
the same process, alternately (best of ``--repeat``). Prints points/s, median and p99
3D error (mm, against the true points), how many points reject the same views, and
the largest difference between old and new where the same views are used.

The machine load (``os.getloadavg``) is printed before and after: wall time on a
shared machine depends on the other jobs.
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BASELINE = "e3d996d"


def load_baseline(rev: str, tmp: Path):
    """The ``triangulate`` module of git revision ``rev`` (with its own ``lens``).

    Both files are written from git into ``tmp`` as a private package and imported.
    """
    pkg = tmp / "pop3d_baseline"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for path, name in (("pop3d/lens.py", "lens.py"), ("pop3d/pipeline/triangulate.py", "triangulate.py")):
        text = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:{path}"], check=True,
                              capture_output=True, text=True).stdout
        (pkg / name).write_text(text.replace("from ..lens import", "from .lens import"))
    sys.path.insert(0, str(tmp))
    return importlib.import_module("pop3d_baseline.triangulate")


def scene(n: int, outliers: float, seed: int = 0):
    """(cameras, true points (N, 3) mm, clean px (4, N, 2), px with outliers (4, N, 2))."""
    sys.path.insert(0, str(REPO / "tests"))
    from pipeline_rig import arena_points, cv_project, rig

    rng = np.random.default_rng(seed)
    cams = rig()
    X = arena_points(n, rng)
    px = np.array([cv_project(c, X) for c in cams]) + rng.normal(0, 1.0, (4, n, 2))
    bad = px.copy()
    idx = np.arange(n)
    hit = rng.random(n) < outliers
    view = rng.integers(0, 4, n)
    ang = rng.uniform(0, 2 * np.pi, n)
    size = rng.uniform(15, 60, n)
    bad[view[hit], idx[hit]] += np.stack([np.cos(ang), np.sin(ang)], -1)[hit] * size[hit, None]
    gone = rng.random(n) < 0.01
    bad[(view[gone] + 1) % 4, idx[gone]] = np.nan
    return cams, X, px, bad


def timed(fn, px, cams, repeat: int):
    """(best wall time s, its CPU time s, result) of ``fn(px, cams)``."""
    best, cpu, res = np.inf, np.inf, None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        res = fn(px, cams)
        if time.perf_counter() - t < best:
            best, cpu = time.perf_counter() - t, time.process_time() - c
    return best, cpu, res


def compare(label, old_mod, new_mod, cams, X, px, repeat: int) -> None:
    """Print speed, errors and agreement of old and new on one point set."""
    n = px.shape[1]
    t_old, c_old, r_old = timed(old_mod.triangulate_points, px, cams, repeat)
    t_new, c_new, r_new = timed(new_mod.triangulate_points, px, cams, repeat)
    print(f"[{label}] {n:,} points x {len(cams)} views")
    for name, t, c, r in (("old", t_old, c_old, r_old), ("new", t_new, c_new, r_new)):
        err = np.linalg.norm(r.points - X, axis=1)
        print(f"  {name}: {t:.3f} s wall ({c:.3f} s CPU) = {n / t:>9,.0f} points/s; 3D error median {np.nanmedian(err):.4f} mm, "
              f"p99 {np.nanpercentile(err, 99):.4f} mm; points with a rejected view "
              f"{int((r.flags & 8 > 0).sum())}")
    e_old = np.linalg.norm(r_old.points - X, axis=1)
    e_new = np.linalg.norm(r_new.points - X, axis=1)
    same = (r_old.used == r_new.used).all(0)
    both = same & np.isfinite(r_old.points).all(1) & np.isfinite(r_new.points).all(1)
    diff = np.abs(r_old.points[both] - r_new.points[both]).max() if both.any() else np.nan
    print(f"  speed-up {t_old / t_new:.2f}x; median error new/old {np.nanmedian(e_new) / np.nanmedian(e_old):.4f}, "
          f"p99 new/old {np.nanpercentile(e_new, 99) / np.nanpercentile(e_old, 99):.4f}; "
          f"same used views on {same.mean() * 100:.3f}% of points; "
          f"max |new - old| where the same views are used {diff:.2e} mm; "
          f"same flags on {(r_old.flags == r_new.flags).mean() * 100:.3f}%")
    # the least-squares optimum of those points (refined to 1e-12 mm): the old code stops
    # when a step is below 1e-5 mm, the new one below 1e-7 mm
    from pop3d.lens import lens_of

    opt = new_mod._refine(r_new.points[both], px[:, both], r_new.used[:, both],
                          [lens_of(c) for c in cams], iterations=100, tol_mm=1e-12)
    print(f"  distance to the least-squares optimum: old max {np.abs(r_old.points[both] - opt).max():.2e} mm, "
          f"new max {np.abs(r_new.points[both] - opt).max():.2e} mm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--outliers", type=float, default=0.02,
                    help="share of points with one view moved by 15-60 px (default 0.02)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    ap.add_argument("--baseline", default=BASELINE,
                    help=f"git revision of the old implementation (default {BASELINE})")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    from pop3d.pipeline import triangulate as new_mod

    tmp = tempfile.TemporaryDirectory()
    old_mod = load_baseline(args.baseline, Path(tmp.name))
    cams, X, px, bad = scene(args.points, args.outliers)
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (shared machine: "
          "wall times depend on the other jobs)")
    compare("clean", old_mod, new_mod, cams, X, px, args.repeat)
    compare(f"outliers {args.outliers:.0%}", old_mod, new_mod, cams, X, bad, args.repeat)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
