"""Video <-> mo-cap synchronisation from LED flashes seen by both systems.

* Video: the maximum pixel value inside a user box rises by more than
  ``threshold`` (30 by default, as in the paper) when the LED turns on.
  The onset is refined below one frame from the partly lit frames (assuming an
  exposure close to the frame period; a constant bias goes into the offset).
* Mo-cap: the sync object shows ``on`` markers (6) while the LED is lit and
  ``off`` (4) otherwise; the onset is half a mo-cap frame before the first
  frame with the LEDs seen.
* Both trains are put on a grid of the flash period: spurious flashes (off the
  grid) are dropped, missed ones leave a gap in the grid index and are filled
  from the fitted period.
* The trains are matched for every whole-period shift; ``mocap = a + b video``
  is fitted on the matched pairs (offset + drift).  Flash trains that are
  exactly periodic cannot tell shifts apart (a missed first flash shifts
  everything by one period and still leaves clean residuals), so shifts whose
  residuals are as good as the best are resolved by a non-periodic ``scorer``
  (e.g. :func:`reprojection_scorer`: markers projected into the video) and
  otherwise reported as ambiguous.

Frame units: video frames are 0-based indices of the mp4 (display order);
mo-cap frames are the file's own frame numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pop3d.errors import Pop3dError
from pop3d.sync import SyncMap

from .ledfind import LedBox, find_led_box
from .synccheck import best_lag, interpolate_points, reprojection_scorer

__all__ = [
    "video_flash_signal", "detect_video_flashes", "mocap_marker_count", "detect_mocap_flashes",
    "SyncResult", "synchronise", "grid_index", "leading_flash", "reprojection_scorer", "best_lag",
    "interpolate_points", "write_sync_array", "find_led_box", "LedBox",
]


def video_flash_signal(path, box, progress=None) -> np.ndarray:
    """Maximum pixel value inside ``box`` for every frame of a video.

    Parameters
    ----------
    path : str or Path
    box : (x, y, w, h) int, px
    progress : tqdm-like, optional (``update(1)`` per frame)

    Returns
    -------
    (F,) float64, 0-255, one value per frame in display order.
    """
    import av

    x, y, w, h = (int(v) for v in box)
    if w <= 0 or h <= 0 or x < 0 or y < 0:
        raise Pop3dError(f"--box {x},{y},{w},{h}: x, y must be >= 0 and w, h > 0")
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise Pop3dError(f"{path}: cannot open video ({exc})") from None
    values = []
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        if x + w > stream.width or y + h > stream.height:
            raise Pop3dError(f"{path}: --box {x},{y},{w},{h} leaves the {stream.width}x{stream.height} frame")
        for frame in container.decode(stream):
            values.append(frame.to_ndarray(format="rgb24")[y:y + h, x:x + w].max())
            if progress is not None:
                progress.update(1)
    return np.asarray(values, dtype=np.float64)


def video_fps(path) -> float:
    """Average frame rate of a video's first stream (e.g. 29.97), Hz."""
    import av

    with av.open(str(path)) as c:
        rate = c.streams.video[0].average_rate
    if not rate:
        raise Pop3dError(f"{path}: the video has no frame rate; pass --fps")
    return float(rate)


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


@dataclass
class SyncResult:
    """Outcome of :func:`synchronise`.

    Attributes
    ----------
    sync : SyncMap
        At every flash of the grid from the first to the last matched one
        (missed flashes filled): first lit video frame of each flash (int), mo-cap frames float (fit).
    a, b : float
        ``mocap_frame = a + b * video_frame``.
    fps, rate : float
        Video and mo-cap rates, Hz.
    shift : int
        Mo-cap grid index matched to video grid index 0.
    pairs : (N, 2) float64 matched (video, mo-cap) onsets.
    residuals_ms : (N,) float64 mo-cap minus fit, ms.
    ambiguous : bool
        Other whole-period shifts fit as well and nothing told them apart.
    candidates : list of dict, one per shift tried (shift, n_pairs, rms_ms, score).
    spurious_video, spurious_mocap : (S,) float64 onsets dropped as off the grid.
    filled : int, grid flashes inside the matched range seen by neither/only one system.
    """

    sync: SyncMap
    a: float
    b: float
    fps: float
    rate: float
    shift: int
    pairs: np.ndarray
    residuals_ms: np.ndarray
    ambiguous: bool
    candidates: list = field(default_factory=list)
    spurious_video: np.ndarray = field(default_factory=lambda: np.empty(0))
    spurious_mocap: np.ndarray = field(default_factory=lambda: np.empty(0))
    filled: int = 0
    warnings: list = field(default_factory=list)

    @property
    def offset_s(self) -> float:
        """Mo-cap clock (s, from its frame 0) at video frame 0."""
        return self.a / self.rate

    @property
    def drift_ppm(self) -> float:
        """Clock drift relative to the nominal rates, ppm."""
        return (self.b * self.fps / self.rate - 1.0) * 1e6

    def summary(self) -> dict:
        """JSON-ready summary."""
        return {
            "offset_s": self.offset_s, "drift_ppm": self.drift_ppm, "a": self.a, "b": self.b,
            "fps": self.fps, "rate": self.rate, "shift": self.shift, "ambiguous": self.ambiguous,
            "n_pairs": int(len(self.pairs)), "n_flashes": int(len(self.sync.video_frames)),
            "filled": self.filled, "rms_ms": float(np.sqrt(np.mean(self.residuals_ms ** 2))),
            "max_abs_residual_ms": float(np.max(np.abs(self.residuals_ms))),
            "spurious_video": self.spurious_video.tolist(), "spurious_mocap": self.spurious_mocap.tolist(),
            "first_video_frame": self.sync.first, "last_video_frame": self.sync.last,
            "candidates": self.candidates, "warnings": self.warnings,
        }


def _fit_pairs(v, m):
    """Least squares ``m = a + b v`` with one round of outlier removal; returns a, b, keep mask."""
    keep = np.ones(v.size, bool)
    for _ in range(2):
        A = np.stack([np.ones(keep.sum()), v[keep]], axis=1)
        (a, b), *_ = np.linalg.lstsq(A, m[keep], rcond=None)
        res = m - (a + b * v)
        sigma = max(1.4826 * np.median(np.abs(res[keep] - np.median(res[keep]))), 0.3)
        keep = np.abs(res) < 5 * sigma
        if keep.sum() < 2:
            keep[:] = True
            break
    return float(a), float(b), keep


def _feasible_centre(v, m, a, b, slack: float = 0.1):
    """Centre of the (a, b) region where every mo-cap onset lies within its frame.

    Mo-cap onsets are quantised to whole frames (uniform errors): the region
    ``|m_k - a - b v_k| <= e`` for ``e`` just above its minimax value is a
    polygon whose centroid is a sharper estimate than least squares.
    Returns (a, b, e) with ``e`` the minimax error (inf if it fails).
    """
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    vc, scale = v.mean(), max(np.ptp(v), 1.0)
    x = (v - vc) / scale
    one = np.ones_like(x)
    A = np.vstack([np.stack([-one, -x], 1), np.stack([one, x], 1)])
    rhs = np.concatenate([-m, m])
    sol = linprog([0, 0, 1], A_ub=np.hstack([A, -np.ones((A.shape[0], 1))]), b_ub=rhs,
                  bounds=[(None, None), (None, None), (0, None)], method="highs")
    if not sol.success:
        return a, b, np.inf
    e = sol.x[2] + slack
    half = np.hstack([A, -(rhs + e)[:, None]])  # A p - (rhs + e) <= 0
    try:
        poly = HalfspaceIntersection(half, sol.x[:2])
        hull = ConvexHull(poly.intersections)
    except Exception:  # degenerate region (qhull): keep the least-squares fit
        return a, b, np.inf
    pts = poly.intersections[hull.vertices]
    c0, c1 = _polygon_centroid(pts)
    return float(c0 - c1 / scale * vc), float(c1 / scale), float(sol.x[2])


def _polygon_centroid(pts):
    x, y = pts[:, 0], pts[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    if abs(area) < 1e-15:
        return pts.mean(axis=0)
    return (np.sum((x + np.roll(x, -1)) * cross) / (6 * area), np.sum((y + np.roll(y, -1)) * cross) / (6 * area))


def synchronise(video_onsets, mocap_onsets, fps: float, rate: float, scorer=None,
                max_drift_ppm: float = 1000.0, rel_tol: float = 1.5, shift: int | None = None,
                video_leading: float | None = None, mocap_leading: float | None = None,
                period_from_mocap: bool = False) -> SyncResult:
    """Match two flash trains and fit ``mocap = a + b video``.

    Parameters
    ----------
    video_onsets : (Kv,) float, video frames.
    mocap_onsets : (Km,) float, mo-cap frame numbers.
    fps, rate : float, nominal video and mo-cap rates (Hz).
    scorer : callable, optional
        ``scorer(video_to_mocap) -> float`` (lower is better), where
        ``video_to_mocap`` maps (N,) video frames to (N,) mo-cap frames. Used to
        choose between shifts whose residuals are equally good.
    max_drift_ppm : float
        Shifts implying a larger clock-rate difference are refused.
    rel_tol : float
        Shifts with an RMS within this factor of the best (or half a mo-cap frame more) compete.
    shift : int, optional
        Force this shift (mo-cap grid index of video grid index 0).
    video_leading, mocap_leading : float, optional
        Approximate onset of a flash already lit in the first frame (see
        :func:`leading_flash`): its onset is unknown, so it counts when the
        trains are matched but not in the fit.
    period_from_mocap : bool
        Put the video flashes on the mo-cap's flash period (converted with the
        nominal rates) instead of their own median interval: the sync object's
        marker count is reliable, while a bird in the LED box adds or hides
        video flashes. The fitted drift is then also held within
        ``max_drift_ppm``: when the matched flashes span too short a time to
        measure it that well, the drift is set to 0 (nominal rates) and only the
        offset is fitted (a warning says so).

    Returns
    -------
    SyncResult
    """
    v_on, m_on, cen_v, cen_m = _with_leading(video_onsets, video_leading, mocap_onsets, mocap_leading)
    im, pm, _ = grid_index(m_on)
    iv, pv, _ = grid_index(v_on, pm / rate * fps if period_from_mocap else None)
    ratio = pm / pv
    span = max(float(np.ptp(v_on[iv >= 0])), 1.0)
    quantisation_ppm = 1.5e6 / span if period_from_mocap else 0.0  # whole-frame onsets move the period
    if abs(ratio * fps / rate - 1) * 1e6 > max_drift_ppm + quantisation_ppm:
        raise Pop3dError(f"flash period is {pv / fps:.3f} s in the video but {pm / rate:.3f} s in the "
                         f"mo-cap: wrong --fps/rate or not the same LED")
    gv, gm, cv, cm = v_on[iv >= 0], m_on[im >= 0], cen_v[iv >= 0], cen_m[im >= 0]
    nv, nm = iv[iv >= 0], im[im >= 0]
    cands = []
    for d in range(int(nm.min() - nv.max()), int(nm.max() - nv.min()) + 1):
        common, jv, jm = np.intersect1d(nv + d, nm, return_indices=True)
        fit = ~cv[jv] & ~cm[jm]
        if common.size < 3 or fit.sum() < 2:
            continue
        a, b, keep = _fit_pairs(gv[jv[fit]], gm[jm[fit]])
        res = (gm[jm[fit]] - (a + b * gv[jv[fit]]))[keep]
        cands.append({"shift": d, "n_pairs": int(keep.sum() + (~fit).sum()),
                      "rms_ms": float(np.sqrt(np.mean(res ** 2)) / rate * 1e3), "a": a, "b": b,
                      "jv": jv[fit][keep], "jm": jm[fit][keep], "span": (int(nv[jv].min()), int(nv[jv].max()))})
    if shift is not None:
        cands = [c for c in cands if c["shift"] == shift]
        if not cands:
            raise Pop3dError(f"shift {shift} leaves fewer than 3 matched flashes")
    if not cands:
        raise Pop3dError(f"the flash trains do not overlap (video {len(gv)}, mo-cap {len(gm)} flashes)")
    if period_from_mocap:
        cands = [_bound_drift(c, gv, gm, fps, rate, max_drift_ppm) for c in cands]
    return _choose(cands, gv, gm, nv, nm, fps, rate, scorer, rel_tol, v_on[iv < 0], m_on[im < 0])


def _bound_drift(c, gv, gm, fps, rate, max_drift_ppm):
    """Hold a candidate's drift within the bound: refit the offset alone at the nominal rate
    when the fitted drift is beyond it or the flashes span too short a time to measure it
    to the bound (timing +-1 video frame over the span)."""
    v, m = gv[c["jv"]], gm[c["jm"]]
    span_s = np.ptp(v) / fps if v.size else 0.0
    drift = (c["b"] * fps / rate - 1.0) * 1e6
    resolvable = span_s > 0 and (1.0 / fps) / span_s * 1e6 < max_drift_ppm
    if resolvable and abs(drift) <= max_drift_ppm:
        return c
    b = rate / fps
    lo, hi = np.max(m - 0.5 - b * (v + 0.5)), np.min(m + 0.5 - b * (v - 0.5))  # every flash within its frames
    a = 0.5 * (lo + hi) if lo <= hi else float(np.median(m - b * v))
    return {**c, "a": float(a), "b": float(b), "drift_fixed": True}


def _with_leading(v_on, v_lead, m_on, m_lead):
    """Onsets with the censored leading flashes prepended, and their censored masks."""
    v_on, m_on = np.asarray(v_on, float), np.asarray(m_on, float)
    cv, cm = np.zeros(v_on.size, bool), np.zeros(m_on.size, bool)
    if v_lead is not None:
        v_on, cv = np.concatenate([[v_lead], v_on]), np.concatenate([[True], cv])
    if m_lead is not None:
        m_on, cm = np.concatenate([[m_lead], m_on]), np.concatenate([[True], cm])
    return v_on, m_on, cv, cm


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


def _choose(cands, gv, gm, nv, nm, fps, rate, scorer, rel_tol, spur_v, spur_m) -> SyncResult:
    most = max(c["n_pairs"] for c in cands)
    pool = [c for c in cands if c["n_pairs"] >= max(3, most // 2)]
    best_rms = min(c["rms_ms"] for c in pool)
    limit = max(rel_tol * best_rms, best_rms + 0.5e3 / rate)
    rivals = [c for c in pool if c["rms_ms"] <= limit]
    warnings, ambiguous = [], False
    if len(rivals) > 1 and scorer is not None:
        for c in rivals:
            c["score"] = float(scorer(lambda f, c=c: c["a"] + c["b"] * np.asarray(f, float)))
        rivals.sort(key=lambda c: c["score"])
        ambiguous = not rivals[0]["score"] < 0.7 * rivals[1]["score"]
    elif len(rivals) > 1:  # most matched flashes wins; a tie is undecidable from the trains
        natural = int(nm.min() - nv.min())
        rivals.sort(key=lambda c: (-c["n_pairs"], abs(c["shift"] - natural)))
        ambiguous = rivals[1]["n_pairs"] == rivals[0]["n_pairs"]
    if ambiguous:
        warnings.append(f"{len(rivals)} whole-period shifts fit the flashes equally well "
                        f"({', '.join(str(c['shift']) for c in rivals)}); chose {rivals[0]['shift']}. "
                        "Check with projected markers (--check-camera, --check-points) or force one with --shift")
    c = rivals[0]
    if c.get("drift_fixed"):
        warnings.append(f"the matched flashes span {np.ptp(gv[c['jv']]) / fps:.1f} s: too short to measure the "
                        "clock drift within the bound, so the nominal rates are used (drift 0) and only the "
                        "offset is fitted")
        return _result(c, gv, gm, nv, fps, rate, cands, ambiguous, warnings, spur_v, spur_m)
    a, b, e = _feasible_centre(gv[c["jv"]], gm[c["jm"]], c["a"], c["b"])
    if e < 0.75:  # errors bounded by the frame quantisation: the minimax fit is sharper
        c = {**c, "a": a, "b": b}
    if e < 0.35:
        warnings.append(f"the flashes kept nearly the same phase within the mo-cap frames (all within "
                        f"+-{e * 1e3 / rate:.1f} ms of a line): frame quantisation does not average out, so the "
                        f"offset is only known to about +-{0.5e3 / rate:.0f} ms and the drift to about "
                        f"{1e6 / max(np.ptp(gv[c['jv']]) / fps * rate, 1):.0f} ppm; refine with --check-camera")
    return _result(c, gv, gm, nv, fps, rate, cands, ambiguous, warnings, spur_v, spur_m)


def _result(c, gv, gm, nv, fps, rate, cands, ambiguous, warnings, spur_v, spur_m) -> SyncResult:
    a, b, jv, jm = c["a"], c["b"], c["jv"], c["jm"]
    n_used = nv[jv]
    A = np.stack([np.ones(jv.size), n_used], axis=1)
    (v0, pv), *_ = np.linalg.lstsq(A, gv[jv], rcond=None)
    grid = np.arange(c["span"][0], c["span"][1] + 1)
    video = np.maximum(np.ceil(v0 + grid * pv), 0).astype(np.int64)  # first frame at/after each onset
    sync = SyncMap(video, a + b * video.astype(np.float64))
    res_ms = (gm[jm] - (a + b * gv[jv])) / rate * 1e3
    warnings.append(f"video frames before {video[0]} and after {video[-1]} lie outside the flashes: no sync there")
    table = [{k: v for k, v in x.items() if k in ("shift", "n_pairs", "rms_ms", "score")} for x in cands]
    return SyncResult(sync, a, b, fps, rate, c["shift"], np.stack([gv[jv], gm[jm]], axis=1), res_ms,
                      ambiguous, table, spur_v, spur_m, int(grid.size - c["n_pairs"]), warnings)


def write_sync_array(path, result: SyncResult, reach: int = 3, n_video_frames: int | None = None):
    """Write the dataset's ``SyncArray`` pickle: (video frames, mo-cap frames), both int64.

    Each pair is the first lit video frame of a flash or up to ``reach`` frames
    later (the LED is still lit for flashes of 0.15 s or more), whichever has
    the fitted mo-cap frame closest to a whole number; ``reach=0`` keeps the
    first lit frames; pairs never pass the video's last frame
    (``n_video_frames - 1``). Returns the largest rounding of the mo-cap
    frames, ms (at most ~1.7 ms with ``reach=3`` at 30 fps / 100 Hz, 5 ms with 0).
    """
    from pop3d.pickles import dump_pickle

    video = result.sync.video_frames.astype(np.int64)
    cand = video[:, None] + np.arange(reach + 1)[None, :]
    exact = result.a + result.b * cand
    off = np.abs(exact - np.rint(exact))
    if n_video_frames is not None:
        off[(cand > n_video_frames - 1) & (np.arange(reach + 1) > 0)] = np.inf
    video = cand[np.arange(video.size), np.argmin(off, axis=1)]
    exact = result.a + result.b * video
    mocap = np.rint(exact).astype(np.int64)
    dump_pickle((video, mocap), path)
    return float(np.max(np.abs(mocap - exact)) / result.rate * 1e3)
