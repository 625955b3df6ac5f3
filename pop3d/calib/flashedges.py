"""When the sync LED switched on and off, as intervals in each system's frames.

* **Video** (:func:`video_edges`): a camera integrates the light over its
  exposure, so the frame in which the LED switches on (or off) is partly lit:
  its brightness between the dark and the lit level gives the edge to a
  fraction of a frame. With an exposure shorter than the frame period an edge
  can fall in the dead time between two exposures; the frames then only say it
  lies in that gap. Frame ``k`` is taken as exposed over ``[k - E/2, k + E/2]``
  (``E`` the exposure as a share of the frame period, 1 by default).
* **Mo-cap** (:func:`mocap_edges`): the LED markers are seen in the rows
  sampled while the LED is lit; each edge lies between the last row of one
  state and the first of the other.

Each flash gives a row ``(on lo, on hi, off lo, off hi)``; an edge not seen (a
flash lit at the start or at the end of the recording) is NaN. The line fit is
:func:`pop3d.calib.syncfit.fit_edges`.

Also here: point onsets (:func:`detect_video_flashes`, :func:`detect_mocap_flashes`),
a flash lit at the start (:func:`leading_flash`) and the flashes' periodic grid
(:func:`grid_index`), which :func:`pop3d.calib.ledsync.synchronise` matches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pop3d.errors import Pop3dError

__all__ = ["FlashEdges", "video_edges", "mocap_edges", "detect_video_flashes", "mocap_marker_count",
           "detect_mocap_flashes", "grid_index", "leading_flash"]


@dataclass
class FlashEdges:
    """Flashes of one system.

    Attributes
    ----------
    onsets : (K,) float64, onset estimates (centre of the on interval) of the flashes whose start is seen.
    leading : float or None, approximate onset of a flash already lit at the first sample.
    edges : (K + (leading is not None), 4) float64, (on lo, on hi, off lo, off hi) per flash, the
        leading flash first; frames of that system.
    clean_share : float, share of the edges with no partly lit frame (video; NaN for the mo-cap). About
        1 - E for an exposure E of the frame period: a share well above 1 - (the exposure assumed) says
        the exposure is shorter than assumed.
    """

    onsets: np.ndarray
    leading: float | None
    edges: np.ndarray
    clean_share: float = float("nan")


def _runs(lit, min_gap: int):
    """(starts, ends) inclusive of the runs of True, gaps shorter than ``min_gap`` samples merged."""
    d = np.diff(np.concatenate([[0], lit.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    if starts.size > 1:
        keep = np.concatenate([[True], starts[1:] - ends[:-1] - 1 >= min_gap])
        first = np.flatnonzero(keep)
        starts, ends = starts[first], np.concatenate([ends[first[1:] - 1], ends[-1:]])
    return starts, ends


def _levels(s, threshold: float):
    """Dark level, lit level, and the noise of the lit share (robust sd of the dark frames / span)."""
    low = float(np.percentile(s, 10))
    high = s[s > low + threshold]
    if not high.size:
        return low, np.nan, np.nan
    lit = float(np.median(high))
    quiet = s[s < low + 0.25 * (lit - low)]  # the dark frames: their median is the dark level (not biased low)
    dark = float(np.median(quiet))
    sd = 1.4826 * float(np.median(np.abs(quiet - dark)))
    return dark, lit, sd / max(lit - dark, 1e-9)


def _on_interval(frac, k: int, E: float, m: float, w: float):
    """Video frames between which the LED switched on, the first lit frame being ``k`` (> 0); a lit
    share counts as partial beyond ``m`` from 0 or 1, and times the edge to +-``w`` (shares)."""
    p, q = frac[k - 1], frac[k]
    if E >= 0.999:  # no dead time: the lit shares of both frames add up to the time lit after the edge
        t = k + 0.5 - (p if p > m else 0.0) - (q if q < 1 - m else 1.0)
        return t - E * w, t + E * w
    dead = (k - 1 + E / 2 - E * w, k - E / 2 + E * w)  # between the two exposures
    if p > m and p >= 1 - q:  # during frame k-1's exposure
        t, near = k - 1 + E / 2 - E * p, p < w
    elif q < 1 - m:  # during frame k's
        t, near = k + E / 2 - E * q, 1 - q < w
    else:
        return dead
    return _widen((t - E * w, t + E * w), dead, near)


def _off_interval(frac, j: int, E: float, m: float, w: float):
    """Video frames between which the LED switched off, the last lit frame being ``j`` (< F - 1)."""
    p, q = frac[j + 1], frac[j]
    if E >= 0.999:
        t = j - 0.5 + (p if p > m else 0.0) + (q if q < 1 - m else 1.0)
        return t - E * w, t + E * w
    dead = (j + E / 2 - E * w, j + 1 - E / 2 + E * w)
    if p > m and p >= 1 - q:
        t, near = j + 1 - E / 2 + E * p, p < w
    elif q < 1 - m:
        t, near = j - E / 2 + E * q, 1 - q < w
    else:
        return dead
    return _widen((t - E * w, t + E * w), dead, near)


def _widen(partial, dead, near: bool):
    """A share within the noise of 0 or 1 may be a clean step: the edge may then also lie in the dead time."""
    return (min(partial[0], dead[0]), max(partial[1], dead[1])) if near else partial


def video_edges(signal, threshold: float = 30.0, exposure: float = 1.0, min_gap: int = 5) -> FlashEdges:
    """Switch-on and switch-off intervals of every flash in a video's LED brightness.

    Parameters
    ----------
    signal : (F,) float, max pixel value in the LED box per frame (0-255).
    threshold : float
        The lit level must be this far above the dark level (10th percentile).
    exposure : float
        Exposure as a share of the frame period (1: the shutter is open the whole frame).
    min_gap : int
        Dark gaps shorter than this many frames inside a flash are ignored (flicker).

    Returns
    -------
    FlashEdges in video frames (0-based, fractional). A frame counts as lit when
    more than half of its exposure is, partly lit when its share is more than three
    times its noise (at least 3 %) from 0 and 1; a partly lit frame times the edge to
    five times that noise (at least 6 %: video coding) of the exposure either side.
    """
    s = np.asarray(signal, dtype=np.float64)
    dark, lit, noise = _levels(s, threshold) if s.size >= 3 else (0.0, np.nan, np.nan)
    if not np.isfinite(lit):
        return FlashEdges(np.empty(0), None, np.empty((0, 4)))
    frac = np.clip((s - dark) / (lit - dark), 0.0, 1.0)
    m, w = max(3 * noise, 0.03), max(5 * noise, 0.06)
    starts, ends = _runs(frac > 0.5, min_gap)
    rows, clean, trusted = [], [], []
    for k, j in zip(starts, ends):
        on = _on_interval(frac, int(k), exposure, m, w) if k > 0 else (np.nan, np.nan)
        off = _off_interval(frac, int(j), exposure, m, w) if j < s.size - 1 else (np.nan, np.nan)
        rows.append([*on, *off])
        big = max(2 * w, 0.12)  # well beyond the noise
        trusted.append([k == 0 or _edge_trusted(frac, int(k), int(k) - 1, int(k) + 1, big),
                        j == s.size - 1 or _edge_trusted(frac, int(j), int(j) + 1, int(j) - 1, big)])
        if k > 0:
            clean.append(frac[k - 1] <= m and frac[k] >= 1 - m)
        if j < s.size - 1:
            clean.append(frac[j + 1] <= m and frac[j] >= 1 - m)
    edges = np.array(rows, dtype=np.float64).reshape(-1, 4)
    leading = -0.5 if starts.size and starts[0] == 0 else None
    seen = edges[1:] if leading is not None else edges
    onsets = (seen[:, 0] + seen[:, 1]) / 2  # every flash keeps its onset (matched on the grid)
    ok = np.repeat(np.array(trusted, bool).reshape(-1, 2), 2, axis=1)
    edges[~ok] = np.nan  # an edge the frames around it contradict is not timed (left out of the fit)
    return FlashEdges(onsets, leading, edges, float(np.mean(clean)) if clean else np.nan)


def _edge_trusted(frac, lit: int, dark: int, inner: int, m: float) -> bool:
    """One switch of the LED lights one exposure partly: an edge between the lit frame ``lit`` and the dark
    frame ``dark`` is timed only when not both are partly lit (by more than ``m`` from 0 and 1) and the
    next frame inside the flash, ``inner``, is lit to within ``m`` (a bird over the LED, or light on it,
    breaks either)."""
    both = m < frac[dark] < 1 - m and m < frac[lit] < 1 - m
    inside = not 0 <= inner < frac.size or frac[inner] >= 1 - m
    return bool(inside and not both)


def mocap_edges(count, frames, on: int = 6, off: int = 4, min_gap: int = 10) -> FlashEdges:
    """Switch-on and switch-off intervals from the sync object's marker count.

    Parameters
    ----------
    count : (T,) int, seen markers per mo-cap row.
    frames : (T,) int, the file's frame numbers.
    on, off : int, marker counts with the LEDs lit / dark (above the midpoint counts as lit).
    min_gap : int, dark gaps shorter than this many rows inside a flash are ignored.

    Returns
    -------
    FlashEdges in mo-cap frame numbers; a flash's onset estimate is half a row before its first lit row.
    """
    lit = np.asarray(count) > (on + off) / 2
    f = np.asarray(frames, dtype=np.float64)
    starts, ends = _runs(lit, min_gap)
    rows = []
    for k, j in zip(starts, ends):
        rows.append([f[k - 1] if k > 0 else np.nan, f[k] if k > 0 else np.nan,
                     f[j] if j < f.size - 1 else np.nan, f[j + 1] if j < f.size - 1 else np.nan])
    edges = np.array(rows, dtype=np.float64).reshape(-1, 4)
    leading = float(f[0] - 0.5) if starts.size and starts[0] == 0 else None
    seen = edges[1:] if leading is not None else edges
    return FlashEdges(seen[:, 1] - 0.5, leading, edges)


# ----------------------------------------------------------------------------- onsets and the flash grid
def detect_video_flashes(signal, threshold: float = 30.0, min_gap: int = 5, subframe: bool = True) -> np.ndarray:
    """Flash onsets in a video brightness signal.

    Parameters
    ----------
    signal : (F,) float, max pixel value per frame.
    threshold : float
        A rise larger than this between consecutive frames starts a flash.
    min_gap : int
        Rises closer than this many frames to the previous one are ignored.
    subframe : bool
        Refine the onset from the partly lit frames around it.

    Returns
    -------
    (K,) float64 video frame (fractional) at which the LED turned on.
    """
    s = np.asarray(signal, dtype=np.float64)
    if s.size < 3:
        return np.empty(0)
    jumps = np.flatnonzero(np.diff(s) > threshold) + 1
    keep = np.concatenate([[True], np.diff(jumps) >= min_gap]) if jumps.size else jumps.astype(bool)
    k = jumps[keep]
    if not subframe or k.size == 0:
        return k.astype(np.float64) - 0.5
    lo = s[np.clip(k - 2, 0, None)]
    hi = np.where(k + 1 < s.size, s[np.clip(k + 1, None, s.size - 1)], np.nan)
    hi = np.where(np.isfinite(hi), hi, np.nanmedian(hi) if np.isfinite(hi).any() else s[k])  # flash on the last frame
    span = np.where(hi - lo > threshold, hi - lo, np.nan)
    lit = np.clip((s[k] - lo) / span, 0, 1) + np.clip((s[np.clip(k - 1, 0, None)] - lo) / span, 0, 1)
    return np.where(np.isfinite(lit), k + 0.5 - lit, k - 0.5)


def mocap_marker_count(points) -> np.ndarray:
    """(T,) int number of seen markers of the sync object; ``points`` (T, M, 3) mm, NaN = missing."""
    return np.all(np.isfinite(points), axis=-1).sum(axis=-1)


def detect_mocap_flashes(count, frames, on: int = 6, off: int = 4, min_gap: int = 10) -> np.ndarray:
    """Flash onsets from the sync object's marker count.

    Parameters
    ----------
    count : (T,) int, seen markers per mo-cap frame.
    frames : (T,) int, the file's frame numbers.
    on, off : int
        Marker counts with the LEDs lit / dark; above the midpoint counts as lit.
    min_gap : int
        Onsets closer than this many mo-cap frames to a previous onset are merged (flicker).

    Returns
    -------
    (K,) float64 mo-cap frame number (fractional) of each onset.
    """
    lit = np.asarray(count) > (on + off) / 2
    frames = np.asarray(frames, dtype=np.float64)
    rise = np.flatnonzero(lit[1:] & ~lit[:-1]) + 1
    if rise.size:
        rise = rise[np.concatenate([[True], np.diff(frames[rise]) >= min_gap])]
    return frames[rise] - 0.5



def grid_index(times, period: float | None = None, tol: float = 0.06):
    """Place flash times on a periodic grid.

    Parameters
    ----------
    times : (K,) float, onsets in one system's frames.
    period : float, optional
        Guess of the period in the same units (median interval by default).
    tol : float
        Largest distance from the grid, as a fraction of the period.

    Returns
    -------
    index : (K,) int64 grid index (-1 for flashes off the grid, i.e. spurious)
    period : float, fitted period
    origin : float, fitted time of index 0
    """
    t = np.asarray(times, dtype=np.float64)
    if t.size < 3:
        raise Pop3dError(f"only {t.size} flash(es) found; need at least 3 (check --box and --threshold)")
    p = float(np.median(np.diff(t))) if period is None else float(period)
    best = None
    for t0 in t[: min(6, t.size)]:
        n = np.rint((t - t0) / p)
        ok = np.abs(t - t0 - n * p) < tol * p
        if best is None or ok.sum() > best[1].sum():
            best = (n, ok)
    assert best is not None  # t has at least 3 onsets
    n, ok = best
    for _ in range(3):  # refine period and origin on the inliers
        A = np.stack([np.ones(ok.sum()), n[ok]], axis=1)
        (t0, p), *_ = np.linalg.lstsq(A, t[ok], rcond=None)
        n = np.rint((t - t0) / p)
        ok = np.abs(t - t0 - n * p) < tol * p
    n = n - n[ok].min()
    idx = np.where(ok, n, -1).astype(np.int64)
    dup = np.flatnonzero(ok[1:] & ok[:-1] & (np.diff(n) == 0))  # two detections in one slot
    idx[dup + 1] = -1
    good = idx >= 0
    return idx, float(p), float(np.mean(t[good] - idx[good] * p))



def leading_flash(signal, threshold: float = 30.0) -> bool:
    """True when the first sample is already lit (a flash began before the recording).

    Parameters
    ----------
    signal : (F,) float brightness (video) or (T,) marker count (mo-cap).
    threshold : float
        Lit = more than this above the dark level (10th percentile); for a
        marker count pass half the on/off difference.
    """
    s = np.asarray(signal, dtype=np.float64)
    return bool(s.size) and bool(s[0] - np.percentile(s, 10) > threshold)
