"""GESD speed: pop3d.qa.gesd vs PyAstronomy's generalizedESD and a plain numpy loop.

Run: .venv/bin/python benchmarks/bench_gesd.py
Prints seconds for n = 300,000 (20% max outliers) and the ratios at n = 30,000.
"""

from __future__ import annotations

import time

import numpy as np

from pop3d.qa.gesd import gesd


def _data(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.abs(rng.normal(0.0, 1.0, n))          # like normalised keypoint errors
    bad = rng.choice(n, n // 30, replace=False)
    x[bad] += rng.uniform(5, 50, bad.size)
    return x


def _numpy_loop(x: np.ndarray, r: int) -> list[int]:
    """Straightforward GESD statistics (mask, mean, std, argmax each step)."""
    keep = np.ones(x.size, bool)
    out = []
    for _ in range(r):
        v = x[keep]
        m, _s = v.mean(), v.std(ddof=1)  # the reference loop computes both
        dev = np.where(keep, np.abs(x - m), -1.0)
        j = int(np.argmax(dev))
        out.append(j)
        keep[j] = False
    return out


def _best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    x = _data(300_000)
    t_big = _best(lambda: gesd(x, max_outliers=60_000))
    print(f"pop3d gesd n=300,000 r=60,000: {t_big:.3f} s (target <= 0.2 s)")
    x30 = _data(30_000, 1)
    r30 = 6_000
    t_fast = _best(lambda: gesd(x30, max_outliers=r30), 5)
    t_loop = _best(lambda: _numpy_loop(x30, r30), 1)
    print(f"pop3d gesd n=30,000 r=6,000: {t_fast * 1e3:.1f} ms")
    print(f"numpy loop n=30,000 r=6,000: {t_loop:.2f} s  ratio {t_loop / t_fast:.0f}x")
    try:
        from PyAstronomy import pyasl
    except ImportError:
        print("PyAstronomy not installed: pip install PyAstronomy for the comparison")
        return
    t_pya = _best(lambda: pyasl.generalizedESD(x30, r30, 0.05), 1)
    print(f"PyAstronomy generalizedESD n=30,000 r=6,000: {t_pya:.2f} s  "
          f"ratio {t_pya / t_fast:.0f}x (target >= 500x)")


if __name__ == "__main__":
    main()
