"""Generalized extreme studentized deviate (GESD) outlier test (Rosner 1983).

The two-sided test removes, one at a time, the point farthest from the mean of
the points that remain, and compares the studentized deviation

    R_i = max |x - mean_i| / s_i        (s_i: sample standard deviation, ddof=1)

with the critical value

    lambda_i = (n - i) t_{p, n-i-1} / sqrt((n - i - 1 + t_{p, n-i-1}^2)(n - i + 1)),
    p = 1 - alpha / (2 (n - i + 1)),

for i = 1..r. The number of outliers is the largest i with R_i > lambda_i.

This implementation is O(n log n): the data are sorted once; the point farthest
from the mean of any remaining set is always at one end of the sorted remainder,
so the remainder is a contiguous slice ``[lo, hi]`` of the sorted data. A forward
pass chooses which end to remove (means from prefix sums of centred data); a
backward pass rebuilds mean and variance of each remainder by Welford *addition*
starting from a two-pass estimate of the final remainder, so no variance is ever
obtained by subtracting large numbers (no cancellation when huge outliers go).

Ties: when several points have the same largest deviation, the one with the
lowest index in ``x`` is removed first (what ``np.argmax`` does in a plain loop).

NaN handling is explicit: with ``nan_policy="omit"`` (default) NaNs are left out
and indices still refer to positions in ``x``; ``"raise"`` refuses them. Infinite
values are always refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import special

from pop3d.errors import Pop3dError

__all__ = ["GesdResult", "GesdError", "gesd", "gesd_critical_values"]


class GesdError(Pop3dError, ValueError):
    """The data cannot be tested (too few values, infinities, NaN with ``nan_policy='raise'``)."""


@dataclass(frozen=True)
class GesdResult:
    """Result of :func:`gesd`.

    Attributes
    ----------
    n_outliers : int
        Number of outliers (largest i with R_i > lambda_i, 0 if none).
    outliers : (n_outliers,) int64
        Indices into ``x`` of the outliers, in order of removal.
    statistics : (r,) float64
        R_1..R_r, the studentized deviation of each removed candidate.
    critical_values : (r,) float64
        lambda_1..lambda_r.
    candidates : (r,) int64
        Indices into ``x`` of all r removed candidates, in order of removal.
    n : int
        Number of finite values tested.
    note : str
        Why fewer than ``max_outliers`` steps were run, if that happened.
    """

    n_outliers: int
    outliers: np.ndarray
    statistics: np.ndarray
    critical_values: np.ndarray
    candidates: np.ndarray = field(repr=False)
    n: int = 0
    note: str = ""

    def mask(self, size: int) -> np.ndarray:
        """Boolean (size,) mask, True at the outliers."""
        out = np.zeros(size, dtype=bool)
        out[self.outliers] = True
        return out


def gesd_critical_values(n: int, r: int, alpha: float = 0.05) -> np.ndarray:
    """Critical values lambda_1..lambda_r of the two-sided GESD test.

    Student-t quantiles come from ``scipy.special.stdtrit`` (what ``scipy.stats.t.isf``
    evaluates, bit for bit, without the ~1 s import of ``scipy.stats``) for fewer than 1000
    degrees of freedom and from the Cornish-Fisher expansion of the t quantile
    in the normal quantile (Abramowitz & Stegun 26.7.5, four terms) above; the
    two agree to < 1e-10 relative there, and the expansion is ~10x faster.

    Parameters
    ----------
    n : int
        Sample size (number of finite values).
    r : int
        Number of steps, at most n - 2.
    alpha : float
        Significance level.

    Returns
    -------
    (r,) float64
    """
    i = np.arange(1, r + 1, dtype=np.float64)
    q = alpha / (2.0 * (n - i + 1))
    df = n - i - 1
    t = np.empty(r)
    big = df >= 1000
    t[big] = _t_isf_large_df(q[big], df[big])
    t[~big] = -special.stdtrit(df[~big], q[~big])  # = scipy.stats.t.isf, without importing scipy.stats
    return (n - i) * t / np.sqrt((df + t * t) * (n - i + 1))


def _t_isf_large_df(q: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Upper-tail Student-t quantile for large ``nu`` (Cornish-Fisher in z)."""
    z = -special.ndtri(q)
    z2 = z * z
    g1 = (z2 + 1) * z / 4
    g2 = ((5 * z2 + 16) * z2 + 3) * z / 96
    g3 = (((3 * z2 + 19) * z2 + 17) * z2 - 15) * z / 384
    g4 = ((((79 * z2 + 776) * z2 + 1482) * z2 - 1920) * z2 - 945) * z / 92160
    return z + (g1 + (g2 + (g3 + g4 / nu) / nu) / nu) / nu


def _check(x, nan_policy: str) -> tuple[np.ndarray, np.ndarray]:
    """Finite values and their indices in ``x`` (1-D float64)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise GesdError(f"gesd expects a 1-D array, got shape {x.shape}")
    nan = np.isnan(x)
    if np.isinf(x).any():
        raise GesdError(f"gesd: {int(np.isinf(x).sum())} infinite value(s) in the data")
    if nan.any():
        if nan_policy == "raise":
            raise GesdError(f"gesd: {int(nan.sum())} NaN value(s) in the data (nan_policy='raise')")
        if nan_policy != "omit":
            raise GesdError(f"gesd: nan_policy must be 'omit' or 'raise', not {nan_policy!r}")
        index = np.flatnonzero(~nan)
        return x[index], index
    return x, np.arange(x.size)


def _tie_orders(sorted_values: np.ndarray, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort order with ties by index: ascending for the low end, descending for the high end.

    ``order`` comes from an unstable (fast) argsort. Within every run of equal
    values the indices are put in ascending order (the low end removes the
    lowest index first) and, for the high end, in descending order (so the
    element at the top of the run is its lowest index). Only tied positions
    are touched.
    """
    n = sorted_values.size
    eq = sorted_values[1:] == sorted_values[:-1]
    if not eq.any():
        return order, order
    tied = np.zeros(n, dtype=bool)
    tied[1:] |= eq
    tied[:-1] |= eq
    pos = np.flatnonzero(tied)
    run = np.cumsum(np.r_[True, ~eq])[pos]                     # run id of each tied position
    asc = order.copy()
    asc[pos] = order[pos][np.lexsort((order[pos], run))]
    desc = order.copy()
    desc[pos] = order[pos][np.lexsort((-order[pos], run))]
    return asc, desc


def _forward(y: np.ndarray, ilo: np.ndarray, ihi: np.ndarray, r: int):
    """Which end to remove at each step; returns the sides and the final slice.

    Only the r + 1 values at each end can ever be removed, so only those (and
    their prefix sums) are used. Runs of removals from one end (skewed data such
    as detector errors: nearly every step removes the top) are found a chunk of
    candidate steps at a time, evaluating the step's rule in numpy (the same
    float64 operations) and taking the first step that switches ends; while the
    removals alternate (runs shorter than :data:`_LONG_RUN`), steps go one at a
    time in Python floats.
    """
    n = y.size
    k = min(r + 1, n)
    prefix = np.concatenate(([0.0], np.cumsum(y)))
    ends = (y[:k], y[::-1][:k], prefix[:k], prefix[::-1][:k], ilo[:k], ihi[::-1][:k])
    lists = None
    jl = jh = 0
    take_hi: list = []
    chunk = _LONG_RUN
    while len(take_hi) < r:
        side = take_hi[-1] if take_hi else True
        t = min(chunk, r - len(take_hi))
        m, stop = _run(ends, n, jl, jh, t, side)
        take_hi += [side] * m
        jh, jl = (jh + m, jl) if side else (jh, jl + m)
        if stop or len(take_hi) == r:
            break
        if m == t:
            chunk *= 2                           # the run goes on: try a longer one
            continue
        lists = lists or [e.tolist() for e in ends]
        jl, jh, stop = _steps(lists, n, jl, jh, r, take_hi)
        chunk = _LONG_RUN
        if stop:
            break
    return take_hi, jl, n - 1 - jh


#: same-end removals in a row after which :func:`_forward` looks for whole runs again
_LONG_RUN = 32


def _steps(lists, n: int, jl: int, jh: int, r: int, take_hi: list):
    """GESD steps one at a time, appended to ``take_hi`` (True = the top), until :data:`_LONG_RUN`
    in a row from one end or ``r`` steps; returns (jl, jh, stopped: all remaining values equal)."""
    a, b, p_lo, p_hi, ia, ib = lists
    run, last = 0, None
    append = take_hi.append
    while len(take_hi) < r and run < _LONG_RUN:
        lo_v, hi_v = a[jl], b[jh]
        if lo_v == hi_v:
            return jl, jh, True  # zero spread, nothing to test
        mean = (p_hi[jh] - p_lo[jl]) / (n - jl - jh)
        dlo = mean - lo_v
        dhi = hi_v - mean
        side = dhi > dlo or (dhi == dlo and ib[jh] < ia[jl])
        append(side)
        if side:
            jh += 1
        else:
            jl += 1
        run, last = (run + 1 if side == last else 1), side
    return jl, jh, False


def _run(ends, n: int, jl: int, jh: int, t: int, side: bool) -> tuple[int, bool]:
    """How many of the next ``t`` steps remove the top (``side`` True) or the bottom in a row,
    and whether the test stops at the first step that does not (all remaining values equal)."""
    a, b, p_lo, p_hi, ia, ib = ends
    i = np.arange(t)
    jl_i, jh_i = (np.full(t, jl), jh + i) if side else (jl + i, np.full(t, jh))
    lo_v, hi_v = a[jl_i], b[jh_i]
    mean = (p_hi[jh_i] - p_lo[jl_i]) / (n - jl_i - jh_i)
    dlo = mean - lo_v
    dhi = hi_v - mean
    top = (dhi > dlo) | ((dhi == dlo) & (ib[jh_i] < ia[jl_i]))
    equal = lo_v == hi_v
    switch = equal | (top != side)
    first = int(np.argmax(switch)) if switch.any() else t
    return first, bool(first < t and equal[first])


def _backward(y: np.ndarray, take_hi: list, lo: int, hi: int) -> np.ndarray:
    """Studentized deviations R_i of the removed points, without cancellation.

    The set before removal i is the final remainder plus the points removed at
    steps i..r. Its sum is a reverse cumulative sum; its sum of squared
    deviations is the final one (two-pass) plus Welford increments
    (c - 1)/c (v - mean_before)^2, all >= 0, so nothing large is subtracted.
    """
    r = len(take_hi)
    if r == 0:
        return np.zeros(0)
    rest = y[lo:hi + 1]
    mean_f = float(rest.mean())
    m2_f = float(((rest - mean_f) ** 2).sum())
    v = _removed_values(y, np.asarray(take_hi, dtype=bool))
    count = rest.size + np.arange(r, 0, -1)                     # size before removal i
    dev_sum = np.cumsum((v - mean_f)[::-1])[::-1]               # sum of (v_j - mean_f), j >= i
    mean = mean_f + dev_sum / count                             # mean of the set before removal i
    mean_after = np.r_[mean[1:], mean_f]                        # mean once v_i is gone
    inc = (count - 1) / count * (v - mean_after) ** 2
    m2 = m2_f + np.cumsum(inc[::-1])[::-1]
    return np.abs(v - mean) / np.sqrt(m2 / (count - 1))


def _removed_values(y: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Values removed at each step, in removal order (positions as in ``_candidates``)."""
    pos = np.where(th, y.size - np.cumsum(th), np.cumsum(~th) - 1)
    return y[pos]


def gesd(x, max_outliers: int | None = None, alpha: float = 0.05,
         nan_policy: str = "omit") -> GesdResult:
    """Two-sided generalized ESD outlier test (Rosner 1983), O(n log n).

    Parameters
    ----------
    x : (n,) array_like of float
        The data, any unit. NaN = missing (see ``nan_policy``).
    max_outliers : int, optional
        Upper bound r on the number of outliers; default 20% of the finite
        values (floor). Clipped to n - 2.
    alpha : float
        Significance level, default 0.05.
    nan_policy : {"omit", "raise"}
        "omit" tests only the finite values (indices still refer to ``x``).

    Returns
    -------
    GesdResult

    Raises
    ------
    GesdError
        Fewer than 3 finite values, infinite values, bad arguments.
    """
    values, index = _check(x, nan_policy)
    n = values.size
    if n < 3:
        raise GesdError(f"gesd needs at least 3 finite values, got {n}")
    if not 0.0 < alpha < 1.0:
        raise GesdError(f"gesd: alpha must be in (0, 1), got {alpha}")
    r = int(0.2 * n) if max_outliers is None else int(max_outliers)
    if r < 0:
        raise GesdError(f"gesd: max_outliers must be >= 0, got {max_outliers}")
    note = ""
    if r > n - 2:
        note = f"max_outliers {r} clipped to n - 2 = {n - 2}"
        r = n - 2
    order = np.argsort(values)
    sorted_values = values[order]
    y = sorted_values - sorted_values[n // 2]          # centre on the median
    asc, desc = _tie_orders(sorted_values, order)
    ilo = index[asc]
    ihi = index[desc]
    take_hi, lo, hi = _forward(y, ilo, ihi, r)
    if len(take_hi) < r:
        note = f"stopped after {len(take_hi)} steps: the remaining values are all equal"
    statistics = _backward(y, take_hi, lo, hi)
    candidates = _candidates(take_hi, ilo, ihi)
    lam = gesd_critical_values(n, len(take_hi), alpha)
    above = np.flatnonzero(statistics > lam)
    k = int(above[-1]) + 1 if above.size else 0
    return GesdResult(k, candidates[:k].copy(), statistics, lam, candidates, n, note)


def _candidates(take_hi: list, ilo: np.ndarray, ihi: np.ndarray) -> np.ndarray:
    """Original indices of the removed points, in removal order."""
    th = np.asarray(take_hi, dtype=bool)
    pos = np.where(th, ihi.size - np.cumsum(th), np.cumsum(~th) - 1)
    return np.where(th, ihi[pos], ilo[pos]).astype(np.int64)
