"""Gaps in the mo-cap tracking: statistics and filling.

A gap is a run of consecutive frames in which a bird's rigid body has no pose
(all its points NaN). Statistics follow the paper's table: gaps of 1 frame,
2-30 frames and more than 30 frames, per bird and body and overall.

Filling works per point series on (F, B, P, 3) arrays:

- ``linear``: straight line between the frames bounding the gap;
- ``spline``: natural cubic spline through the 5 tracked frames on each side of the gap;
- ``hybrid``: triangulated detector predictions inside the gap, optionally
  smoothed in time (running median, then running mean, ``smooth_frames``
  frames each) and corrected with the neighbouring mo-cap (the offset
  between mo-cap and triangulation at both ends of the gap, blended linearly
  across it). Points the detector could not triangulate fall back to linear.

Only interior gaps are filled (a gap at the start or end of the recording has
no second anchor). Every filled value remembers its method in a (F, B, P)
uint8 code array (:data:`FILL_CODES`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from pop3d.errors import Pop3dError

from .lastaxis import all_finite

__all__ = ["FILL_CODES", "MEASURED", "LINEAR", "SPLINE", "HYBRID", "MISSING", "GapStats",
           "gap_runs", "body_missing", "gap_statistics", "FillResult", "fill_gaps"]

MEASURED, LINEAR, SPLINE, HYBRID, MISSING = 0, 1, 2, 3, 255
FILL_CODES = {MEASURED: "measured", LINEAR: "linear", SPLINE: "spline", HYBRID: "hybrid",
              MISSING: "missing"}
_CATEGORIES = ("1", "2-30", ">30")


def gap_runs(missing) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True along axis 0, for every series at once.

    Parameters
    ----------
    missing : (F, ...) bool
        True where the series has no value.

    Returns
    -------
    series : (G,) int64
        Flat index of the series (C order over the trailing axes).
    start : (G,) int64
        First missing frame of each run.
    length : (G,) int64
        Frames in the run. Runs are sorted by series, then start.
    """
    m = np.asarray(missing, dtype=bool)
    F = m.shape[0]
    flat = m.reshape(F, -1).T                                   # (S, F)
    pad = np.zeros((flat.shape[0], F + 2), dtype=np.int8)
    pad[:, 1:-1] = flat
    d = np.diff(pad, axis=1)
    s_series, s_start = np.nonzero(d == 1)
    _, e_end = np.nonzero(d == -1)
    return s_series.astype(np.int64), s_start.astype(np.int64), (e_end - s_start).astype(np.int64)


def body_missing(points, species) -> np.ndarray:
    """(F, B, NB) bool: True where a rigid body has no pose (all its points NaN).

    Parameters
    ----------
    points : (F, B, P, 3) float64, world mm, NaN = missing
    species : pop3d.species.Species
    """
    nan = ~all_finite(np.asarray(points))                          # (F, B, P)
    out = [nan[:, :, species.body_point_index(b)].all(-1) for b in range(len(species.bodies))]
    return np.stack(out, axis=-1)


@dataclass(frozen=True)
class GapStats:
    """Gap counts like the paper's table.

    Attributes
    ----------
    birds : tuple of str (B)
    bodies : tuple of str (NB), rigid-body prefixes
    counts : (B, NB, 3) int64
        Number of gaps of 1, 2-30 and > 30 frames.
    frames : (B, NB, 3) int64
        Frames inside those gaps.
    n_frames : int
        Frames in the sequence.
    edge : (B, NB) int64
        How many of the gaps touch the first or last frame (cannot be interpolated).
    """

    birds: tuple
    bodies: tuple
    counts: np.ndarray
    frames: np.ndarray
    n_frames: int
    edge: np.ndarray

    def rows(self) -> list[dict]:
        """One dict per bird and body, plus ``overall`` rows per body and in total."""
        out = []
        for b, bird in enumerate(self.birds):
            for k, body in enumerate(self.bodies):
                out.append(self._row(bird, body, self.counts[b, k], self.frames[b, k], 1))
        for k, body in enumerate(self.bodies):
            out.append(self._row("overall", body, self.counts[:, k].sum(0), self.frames[:, k].sum(0),
                                 len(self.birds)))
        out.append(self._row("overall", "all", self.counts.sum((0, 1)), self.frames.sum((0, 1)),
                             len(self.birds) * len(self.bodies)))
        return out

    def _row(self, bird, body, counts, frames, n_series) -> dict:
        total = max(self.n_frames * n_series, 1)
        row = {"bird": bird, "body": body}
        for c, name in enumerate(_CATEGORIES):
            row[f"gaps_{name}"] = int(counts[c])
            row[f"frames_{name}"] = int(frames[c])
        row["missing_percent"] = round(100.0 * float(np.sum(frames)) / total, 3)
        return row

    def table(self) -> str:
        """Plain-text table (bird, body, gaps per category, % frames missing)."""
        head = f"{'bird':<12}{'body':<6}{'1':>8}{'2-30':>8}{'>30':>8}{'missing %':>11}"
        lines = [head]
        for r in self.rows():
            lines.append(f"{r['bird']:<12}{r['body']:<6}{r['gaps_1']:>8}{r['gaps_2-30']:>8}"
                         f"{r['gaps_>30']:>8}{r['missing_percent']:>11.2f}")
        return "\n".join(lines)


def gap_statistics(points, species, birds, missing=None) -> GapStats:
    """Gap statistics per bird and rigid body.

    Parameters
    ----------
    points : (F, B, P, 3) float64, world mm, NaN = missing
    species : pop3d.species.Species
    birds : sequence of str (B)
    missing : (F, B, NB) bool, optional, ``body_missing(points, species)`` when already known
    """
    miss = body_missing(points, species) if missing is None else missing       # (F, B, NB)
    F, B, NB = miss.shape
    series, start, length = gap_runs(miss)
    cat = np.digitize(length, [2, 31])                            # 0: 1, 1: 2-30, 2: >30
    counts = np.zeros((B * NB, 3), np.int64)
    frames = np.zeros((B * NB, 3), np.int64)
    np.add.at(counts, (series, cat), 1)
    np.add.at(frames, (series, cat), length)
    edge = np.zeros(B * NB, np.int64)
    np.add.at(edge, series, ((start == 0) | (start + length == F)).astype(np.int64))
    return GapStats(tuple(birds), tuple(b.prefix for b in species.bodies),
                    counts.reshape(B, NB, 3), frames.reshape(B, NB, 3), F, edge.reshape(B, NB))


@dataclass
class FillResult:
    """Filled points and how every value was obtained.

    Attributes
    ----------
    points : (F, B, P, 3) float64, world mm, NaN where still missing
    method : (F, B, P) uint8, :data:`FILL_CODES` (0 measured, 1 linear, 2 spline, 3 hybrid, 255 missing)
    """

    points: np.ndarray
    method: np.ndarray

    def counts(self) -> dict:
        """Number of point values per method name."""
        values, n = np.unique(self.method, return_counts=True)
        return {FILL_CODES[int(v)]: int(c) for v, c in zip(values, n)}


def _fillable(miss: np.ndarray, max_gap: int | None) -> np.ndarray:
    """(F, S) bool: interior gap frames no longer than ``max_gap``."""
    F = miss.shape[0]
    series, start, length = gap_runs(miss)
    keep = (start > 0) & (start + length < F)
    if max_gap is not None:
        keep &= length <= max_gap
    out = np.zeros(miss.T.shape, dtype=bool)                       # (S, F)
    for s, a, n in zip(series[keep], start[keep], length[keep]):
        out[s, a:a + n] = True
    return out.T


def _fill_series(values: np.ndarray, fill: np.ndarray, method: str, anchors: int = 5) -> np.ndarray:
    """Interpolate the (F, S, 3) series at ``fill`` (F, S) frames from their finite frames.

    ``spline``: per gap, a natural cubic spline through the ``anchors`` tracked
    frames on each side (a local fill, like mo-cap software's spline fill; a
    spline through the whole trajectory overshoots across long gaps).
    """
    out = values.copy()
    t = np.arange(values.shape[0], dtype=np.float64)
    for s in np.flatnonzero(fill.any(0)):
        ok = np.isfinite(values[:, s]).all(-1)
        at = np.flatnonzero(fill[:, s])
        if ok.sum() < 2:
            continue
        if method == "spline" and ok.sum() >= 4:
            _spline_gaps(out, values, ok, fill[:, s], s, t, anchors)
        else:
            for k in range(3):
                out[at, s, k] = np.interp(t[at], t[ok], values[ok, s, k])
    return out


def _spline_gaps(out, values, ok, fill_s, s, t, anchors: int) -> None:
    """Fill each gap of series ``s`` with a local natural cubic spline."""
    from scipy.interpolate import CubicSpline  # here: `pop3d qa` never fills gaps (0.3-0.5 s import)

    known = np.flatnonzero(ok)
    _, start, length = gap_runs(fill_s)
    for a, n in zip(start, length):
        i = np.searchsorted(known, a)
        use = known[max(i - anchors, 0):i + anchors]
        if use.size < 4 or use[0] >= a or use[-1] < a + n:
            use = known
        spline = CubicSpline(t[use], values[use, s], axis=0, bc_type="natural")
        out[a:a + n, s] = spline(t[a:a + n])


def _edge_offsets(mocap: np.ndarray, tri: np.ndarray, fill: np.ndarray, window: int) -> np.ndarray:
    """(F, S, 3) offset mocap - triangulation, blended linearly across each gap."""
    F, S = fill.shape
    offset = np.zeros((F, S, 3))
    diff = mocap - tri                                                # finite where both exist
    series, start, length = gap_runs(fill)
    for s, a, n in zip(series, start, length):
        before = diff[max(a - window, 0):a, s]
        after = diff[a + n:a + n + window, s]
        d0 = np.nanmedian(before, 0) if np.isfinite(before).all(-1).any() else None
        d1 = np.nanmedian(after, 0) if np.isfinite(after).all(-1).any() else None
        d0 = d1 if d0 is None else d0
        d1 = d0 if d1 is None else d1
        if d0 is None:
            continue
        w = (np.arange(n) + 1.0) / (n + 1.0)
        offset[a:a + n, s] = (1 - w)[:, None] * d0 + w[:, None] * d1
    return offset


def _hybrid(values, fill, tri, smooth_frames: int, correct: bool, window: int):
    """Triangulated values inside the gaps (smoothed, offset-corrected); NaN where none."""
    tri = np.asarray(tri, dtype=np.float64)
    if smooth_frames > 1:
        tri = _smooth(_rolling_median(tri, smooth_frames), smooth_frames)
    out = np.where(fill[..., None], tri, np.nan)
    if correct:
        out = out + _edge_offsets(values, tri, fill, window)
    return out


def _rigid_bodies(pts, tri, species, fill):
    """Triangulated points replaced by rigid fits of each body inside the gaps.

    Parameters
    ----------
    pts : (F, B, P, 3) mo-cap points (NaN in gaps); tri : (F, B, P, 3) triangulated
    fill : (F, B, P) bool, values to fill

    Returns
    -------
    (F, B, P, 3) float64: ``tri`` where no fit was possible, else the fitted body
    """
    from pop3d.pipeline.kabsch import kabsch

    out = tri.copy()
    F, B = pts.shape[:2]
    for n in range(len(species.bodies)):
        idx = species.body_point_index(n)
        need = fill[:, :, idx].any(-1)                                       # (F, B)
        series, start, length = gap_runs(need)
        for b, a, m in zip(series, start, length):
            ref = pts[a - 1, b, idx]                                         # body before the gap
            if a == 0 or not np.isfinite(ref).all():
                continue
            meas = tri[a:a + m, b, idx]
            fit = kabsch(np.broadcast_to(ref, meas.shape), meas)
            body = np.einsum("tij,pj->tpi", fit.R, ref) + fit.t[:, None]
            ok = np.isfinite(body).all(-1).all(-1)
            out[a:a + m, b, idx] = np.where(ok[:, None, None], body, tri[a:a + m, b, idx])
    return out


def _rolling_median(x: np.ndarray, size: int) -> np.ndarray:
    """NaN-aware centred running median over axis 0 of (F, S, 3), removing detector spikes."""
    from numpy.lib.stride_tricks import sliding_window_view

    half = size // 2
    out = np.full_like(x, np.nan)
    for s in np.flatnonzero(np.isfinite(x).all(-1).any(0)):
        pad = np.concatenate([np.full((half, 3), np.nan), x[:, s], np.full((half, 3), np.nan)])
        win = sliding_window_view(pad, size, axis=0)                         # (F, 3, size)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(win, axis=-1)
        out[:, s] = np.where(np.isfinite(x[:, s]), med, np.nan)
    return out


def _smooth(x: np.ndarray, size: int) -> np.ndarray:
    """NaN-aware moving average over axis 0 (window ``size`` frames)."""
    from scipy.ndimage import uniform_filter1d

    ok = np.isfinite(x)
    num = uniform_filter1d(np.where(ok, x, 0.0), size, axis=0, mode="nearest")
    den = uniform_filter1d(ok.astype(np.float64), size, axis=0, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok & (den > 0), num / den, np.nan)


def fill_gaps(points, method: str = "linear", triangulated=None, max_gap: int | None = None,
              smooth_frames: int = 3, correct_offset: bool = False, window: int = 5,
              species=None) -> FillResult:
    """Fill interior gaps of every point series.

    Parameters
    ----------
    points : (F, B, P, 3) float64, world mm, NaN = missing
    method : {"linear", "spline", "hybrid"}
    triangulated : (F, B, P, 3) float64, world mm, NaN = missing
        Triangulated detector predictions; required for ``hybrid`` (points the
        detector does not predict, e.g. markers, are NaN and fall back to linear).
    max_gap : int, optional
        Leave gaps longer than this (frames) unfilled.
    smooth_frames : int
        ``hybrid``: running-median then running-mean window over the triangulated
        values, frames (1 = none).
    correct_offset : bool
        ``hybrid``: add the mo-cap minus triangulation offset at the gap ends, blended across.
    window : int
        ``hybrid``: frames on each side used for that offset (median).
    species : pop3d.species.Species, optional
        ``hybrid``: with it, each body's points are the rigid fit (Kabsch) of
        the body as last seen by the mo-cap before the gap onto the
        triangulated keypoints (>= 3 needed), so keypoints the detector misses
        (occluded) and the markers are filled too, and detector noise averages
        over the body's keypoints. Frames with fewer than 3 triangulated
        keypoints use the triangulated values themselves.

    Returns
    -------
    FillResult
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 4 or pts.shape[-1] != 3:
        raise Pop3dError(f"fill_gaps: points must be (F, B, P, 3), got {pts.shape}")
    if method not in ("linear", "spline", "hybrid"):
        raise Pop3dError(f"fill_gaps: unknown method {method!r} (linear, spline, hybrid)")
    F, B, P, _ = pts.shape
    flat = pts.reshape(F, B * P, 3)
    miss = ~np.isfinite(flat).all(-1)
    fill = _fillable(miss, max_gap)
    codes = np.where(miss, MISSING, MEASURED).astype(np.uint8)
    if method == "hybrid":
        if triangulated is None or np.shape(triangulated) != pts.shape:
            raise Pop3dError(f"fill_gaps: hybrid needs triangulated points of shape {pts.shape}")
        tri = np.asarray(triangulated, dtype=np.float64)
        if species is not None:
            tri = _rigid_bodies(pts, tri, species, fill.reshape(F, B, P))
        hyb = _hybrid(flat, fill, tri.reshape(F, B * P, 3), smooth_frames, correct_offset, window)
        got = fill & np.isfinite(hyb).all(-1)
        out = flat.copy()
        out[got] = hyb[got]
        codes[got] = HYBRID
        rest = fill & ~got
        # linear fallback bridges from the nearest known values, mo-cap or detector
        out = _fill_series(out, rest, "linear")
        codes[rest & np.isfinite(out).all(-1)] = LINEAR
    else:
        out = _fill_series(flat, fill, method)
        codes[fill & np.isfinite(out).all(-1)] = LINEAR if method == "linear" else SPLINE
    return FillResult(out.reshape(F, B, P, 3), codes.reshape(F, B, P))
