"""GESD: the O(n log n) implementation against a straightforward one kept here."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pop3d.qa.gesd import GesdError, gesd


def reference_gesd(x, max_outliers=None, alpha=0.05):
    """Plain GESD: recompute mean and std of the remainder at every step."""
    x = np.asarray(x, dtype=np.float64)
    valid = ~np.isnan(x)
    n = int(valid.sum())
    r = int(0.2 * n) if max_outliers is None else min(int(max_outliers), n - 2)
    rest = valid.copy()
    stat, lam, idx = [], [], []
    for i in range(1, r + 1):
        v = x[rest]
        if v.max() == v.min():
            break
        mean = v.mean()
        s = v.std(ddof=1)
        dev = np.where(rest, np.abs(x - mean), -1.0)
        j = int(np.argmax(dev))          # first (lowest) index among ties
        stat.append(dev[j] / s)
        idx.append(j)
        rest[j] = False
        p = 1 - alpha / (2 * (n - i + 1))
        t = stats.t.ppf(p, n - i - 1)
        lam.append((n - i) * t / np.sqrt((n - i - 1 + t ** 2) * (n - i + 1)))
    stat, lam = np.array(stat), np.array(lam)
    above = np.flatnonzero(stat > lam)
    k = int(above[-1]) + 1 if above.size else 0
    return k, np.array(idx[:k], dtype=int), stat, lam, np.array(idx, dtype=int)


def _compare(x, **kw):
    res = gesd(x, **kw)
    k, out, stat, lam, cand = reference_gesd(x, kw.get("max_outliers"), kw.get("alpha", 0.05))
    assert res.n_outliers == k
    np.testing.assert_array_equal(res.candidates, cand)
    np.testing.assert_array_equal(res.outliers, out)
    np.testing.assert_allclose(res.statistics, stat, rtol=1e-9, atol=0)
    np.testing.assert_allclose(res.critical_values, lam, rtol=1e-9, atol=0)
    return res


@pytest.mark.parametrize("seed", range(8))
def test_matches_reference_random_with_outliers(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, 600))
    x = rng.normal(5.0, 2.0, n)
    bad = rng.choice(n, size=max(1, n // 25), replace=False)
    x[bad] += rng.choice([-1, 1], bad.size) * rng.uniform(8, 40, bad.size)
    res = _compare(x)
    assert set(bad.tolist()) <= set(res.outliers.tolist()) or res.n_outliers >= bad.size // 2


def test_matches_reference_one_sided_heavy_tail():
    rng = np.random.default_rng(42)
    x = np.abs(rng.standard_t(2, 2000)) * 3 + 10
    _compare(x, max_outliers=400)


def test_ties_go_to_lower_index():
    # duplicated values at both ends and a symmetric pair (mean exactly 0)
    x = np.array([0.0, 8.0, 1.0, -8.0, 8.0, -1.0, 0.5, -0.5, -8.0, 0.25, -0.25, 0.0])
    res = _compare(x, max_outliers=6)
    assert res.candidates[0] == 1          # +8 at index 1 ties -8 at index 3; lower index first
    # then the mean moves below 0, so the other +8 (index 4) is farther than the -8s
    assert res.candidates.tolist()[:4] == [1, 4, 3, 8]


def test_integer_data_with_many_ties():
    rng = np.random.default_rng(7)
    x = rng.integers(0, 6, 500).astype(float)
    x[[3, 90, 91]] = [40.0, 40.0, -30.0]
    res = _compare(x, max_outliers=50)
    assert res.outliers[:3].tolist() == [3, 90, 91]


def test_known_rosner_example():
    # NIST handbook example (Rosner 1983 data): 3 outliers with r = 10
    x = [-0.25, 0.68, 0.94, 1.15, 1.20, 1.26, 1.26, 1.34, 1.38, 1.43, 1.49, 1.49, 1.55, 1.56,
         1.58, 1.65, 1.69, 1.70, 1.76, 1.77, 1.81, 1.91, 1.94, 1.96, 1.99, 2.06, 2.09, 2.10,
         2.14, 2.15, 2.23, 2.24, 2.26, 2.35, 2.37, 2.40, 2.47, 2.54, 2.62, 2.64, 2.90, 2.92,
         2.92, 2.93, 3.21, 3.26, 3.30, 3.59, 3.68, 4.30, 4.64, 5.34, 5.42, 6.01]
    res = _compare(x, max_outliers=10)
    assert res.n_outliers == 3
    np.testing.assert_allclose(res.statistics[:3], [3.118, 2.942, 3.179], atol=1e-3)
    np.testing.assert_allclose(res.critical_values[:3], [3.159, 3.151, 3.144], atol=1e-3)
    assert sorted(np.asarray(x)[res.outliers].tolist()) == [5.34, 5.42, 6.01]


def test_no_cancellation_with_huge_offset_and_outliers():
    # Running sums of x and x**2 would lose ~1e-6 relative here; the result must
    # equal the reference run on the exactly shifted data (GESD is shift invariant,
    # and x - 1e9 is exact for these values).
    rng = np.random.default_rng(3)
    x = 1e9 + rng.normal(0, 1, 3000)
    x[:30] = 1e9 + rng.choice([-1, 1], 30) * 1e7
    res = gesd(x, max_outliers=100)
    k, out, stat, lam, cand = reference_gesd(x - 1e9, 100)
    assert res.n_outliers == k >= 30
    np.testing.assert_array_equal(res.candidates, cand)
    np.testing.assert_allclose(res.statistics, stat, rtol=1e-9, atol=0)
    assert set(range(30)) <= set(res.outliers.tolist())


def test_moderate_offset_matches_reference_directly():
    rng = np.random.default_rng(4)
    x = 1e5 + rng.normal(0, 1, 3000)
    x[:20] = 1e5 + rng.choice([-1, 1], 20) * 1e4
    _compare(x, max_outliers=200)


def test_nan_policy():
    rng = np.random.default_rng(1)
    x = rng.normal(0, 1, 200)
    x[5] = 30
    x[[10, 20]] = np.nan
    res = _compare(x)
    assert 5 in res.outliers and res.n == 198
    assert 10 not in res.candidates and 20 not in res.candidates
    with pytest.raises(GesdError, match="NaN"):
        gesd(x, nan_policy="raise")


def test_bad_input_messages():
    with pytest.raises(GesdError, match="at least 3"):
        gesd([1.0, np.nan, 2.0])
    with pytest.raises(GesdError, match="infinite"):
        gesd([1.0, np.inf, 2.0, 3.0])
    with pytest.raises(GesdError, match="1-D"):
        gesd(np.zeros((3, 3)))


def test_constant_data_and_clipping():
    res = gesd(np.ones(50))
    assert res.n_outliers == 0 and res.statistics.size == 0 and "equal" in res.note
    res = gesd([1.0, 2.0, 3.0, 100.0], max_outliers=10)
    assert res.statistics.size <= 2 and "clipped" in res.note


def test_default_max_outliers_is_20_percent():
    x = np.random.default_rng(0).normal(size=1000)
    assert gesd(x).statistics.size == 200
    assert gesd(x, max_outliers=0).n_outliers == 0


def test_clean_normal_data_rarely_flags():
    flagged = 0
    for seed in range(20):
        x = np.random.default_rng(100 + seed).normal(size=500)
        flagged += gesd(x).n_outliers > 0
    assert flagged <= 4          # alpha = 0.05 per data set


def test_top_level_api():
    import pop3d
    res = pop3d.gesd(np.r_[np.zeros(10), np.arange(10) * 0.1, 50.0], max_outliers=3)
    assert res.n_outliers >= 1 and res.outliers[0] == 20


def _forward_one_step_at_a_time(y, ilo, ihi, r):
    """The GESD forward pass as the test defines it, one removal per iteration."""
    n = y.size
    prefix = np.concatenate(([0.0], np.cumsum(y)))
    jl = jh = 0
    take_hi = []
    for _ in range(r):
        lo_v, hi_v = y[jl], y[n - 1 - jh]
        if lo_v == hi_v:
            break
        mean = (prefix[n - jh] - prefix[jl]) / (n - jl - jh)
        dlo, dhi = mean - lo_v, hi_v - mean
        top = dhi > dlo or (dhi == dlo and ihi[n - 1 - jh] < ilo[jl])
        take_hi.append(bool(top))
        jh, jl = (jh + 1, jl) if top else (jh, jl + 1)
    return take_hi, jl, n - 1 - jh


@pytest.mark.parametrize("kind", ["skewed", "normal", "ties", "mixed", "constant_tail"])
def test_forward_runs_match_one_step_at_a_time(kind):
    """The chunked runs of the forward pass take exactly the steps of the plain loop."""
    import importlib

    mod = importlib.import_module("pop3d.qa.gesd")
    rng = np.random.default_rng(11)
    x = {"skewed": np.abs(rng.normal(0, 1, 20000)) ** 2,
         "normal": rng.normal(0, 1, 20000),
         "ties": rng.integers(0, 6, 5000).astype(float),
         "mixed": np.r_[np.abs(rng.normal(0, 1, 20000)), -np.abs(rng.normal(0, 4, 300))],
         "constant_tail": np.r_[np.zeros(3000), rng.uniform(1, 2, 40)]}[kind]
    n = x.size
    order = np.argsort(x)
    sv = x[order]
    y = sv - sv[n // 2]
    asc, desc = mod._tie_orders(sv, order)
    idx = rng.permutation(n)
    for r in (0, 1, 31, 33, int(0.2 * n), n - 2):
        assert mod._forward(y, idx[asc], idx[desc], r) == _forward_one_step_at_a_time(y, idx[asc], idx[desc], r)
