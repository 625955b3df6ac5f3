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
from pop3d.video.probe import iter_frames, probe_video

from .flashedges import (FlashEdges, detect_mocap_flashes, detect_video_flashes, grid_index, leading_flash,
                         mocap_edges, mocap_marker_count, video_edges)
from .ledfind import LedBox, find_led_box, led_in_box
from .syncarray import END_REACH, write_sync_array
from .synccheck import best_lag, interpolate_points, reprojection_scorer
from .syncfit import (CLAIM_SIGMAS, CLOCK_PRIOR_SD_PPM, EDGE_MISS_FRAMES, EdgeFit, bound_drift, edge_rows,
                      feasible_centre, fit_candidate_on_edges, fit_edges, fit_offset_edges, fit_pairs,
                      rivals_on_edges)

__all__ = [
    "video_flash_signal", "detect_video_flashes", "mocap_marker_count", "detect_mocap_flashes",
    "SyncResult", "synchronise", "grid_index", "leading_flash", "reprojection_scorer", "best_lag",
    "interpolate_points", "write_sync_array", "END_REACH", "find_led_box", "led_in_box", "LedBox", "video_edges", "mocap_edges",
    "FlashEdges", "EdgeFit", "fit_edges", "edge_rows", "EDGE_MISS_FRAMES",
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
    x, y, w, h = (int(v) for v in box)
    if w <= 0 or h <= 0 or x < 0 or y < 0:
        raise Pop3dError(f"--box {x},{y},{w},{h}: x, y must be >= 0 and w, h > 0")
    W, H = probe_video(path).size
    if x + w > W or y + h > H:
        raise Pop3dError(f"{path}: --box {x},{y},{w},{h} leaves the {W}x{H} frame")
    values = []
    for _, image in iter_frames(path, "rgb24", threads=True):
        values.append(image[y:y + h, x:x + w].max())
        if progress is not None:
            progress.update(1)
    return np.asarray(values, dtype=np.float64)


def video_fps(path) -> float:
    """Average frame rate of a video's first stream (e.g. 29.97), Hz."""
    rate = probe_video(path).fps
    if not rate:
        raise Pop3dError(f"{path}: the video has no frame rate; pass --fps")
    return rate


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
    untimed : (N,) bool, pairs whose switch-on edge the frames around it contradict (a bird over the LED):
        in the onset fit only where too few others are; the edges leave them out.
    ambiguous : bool
        Other whole-period shifts fit as well and nothing told them apart.
    candidates : list of dict, one per shift tried (shift, n_pairs, rms_ms, score).
    spurious_video, spurious_mocap : (S,) float64 onsets dropped as off the grid.
    filled : int, grid flashes inside the matched range seen by neither/only one system.
    edge_boxes : (N, 4) float64, the matched LED edges (video lo, hi, mo-cap lo, hi) the fit used
        (empty when fitted on onsets alone).
    edge_fit : EdgeFit or None, the fit on those edges (drift and its spread), see
        :func:`pop3d.calib.syncfit.fit_edges`.
    drift_claim_ppm : float, the drift is identified when :data:`pop3d.calib.syncfit.CLAIM_SIGMAS` times its
        1-sigma is within this (every edge consistent with one line, none left out).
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
    edge_boxes: np.ndarray = field(default_factory=lambda: np.empty((0, 4)))
    edge_fit: EdgeFit | None = None
    drift_claim_ppm: float = 20.0
    untimed: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    @property
    def drift_identified(self) -> bool | None:
        """The edges measure the drift: ``CLAIM_SIGMAS`` times its posterior 1-sigma within
        ``drift_claim_ppm``, every edge consistent and none left out (None: fitted on onsets alone)."""
        if self.edge_fit is None:
            return None
        f = self.edge_fit
        return bool(CLAIM_SIGMAS * f.drift_sd_ppm <= self.drift_claim_ppm
                    and f.miss <= EDGE_MISS_FRAMES and f.kept.all())

    @property
    def drift_sd_ppm(self) -> float:
        """1-sigma of ``drift_ppm`` (the edges with the clocks' prior; the prior alone without edges), ppm."""
        return float(self.edge_fit.drift_sd_ppm) if self.edge_fit is not None else CLOCK_PRIOR_SD_PPM

    def edge_window(self):
        """(lo, hi) offsets ``a`` (mo-cap frames, at the current ``b``) that keep every matched LED edge
        inside its video and mo-cap boxes; None without edges (``lo > hi`` when they disagree)."""
        if not len(self.edge_boxes):
            return None
        _, lo, hi, _ = fit_offset_edges(self.edge_boxes, self.b)
        return lo, hi

    @property
    def offset_s(self) -> float:
        """Mo-cap clock (s, from its frame 0) at video frame 0."""
        return self.a / self.rate

    @property
    def drift_ppm(self) -> float:
        """Clock drift relative to the nominal rates, ppm."""
        return (self.b * self.fps / self.rate - 1.0) * 1e6

    def summary(self) -> dict:
        """JSON-ready summary; the residuals are those of the flashes whose switch-on was timed (see
        ``untimed``) while any are."""
        timed = ~self.untimed if self.untimed.size == self.residuals_ms.size and (~self.untimed).any() else \
            np.ones(self.residuals_ms.size, bool)
        res = self.residuals_ms[timed]
        return {
            "offset_s": self.offset_s, "drift_ppm": self.drift_ppm, "a": self.a, "b": self.b,
            "fps": self.fps, "rate": self.rate, "shift": self.shift, "ambiguous": self.ambiguous,
            "n_pairs": int(len(self.pairs)), "n_flashes": int(len(self.sync.video_frames)),
            "filled": self.filled, "rms_ms": float(np.sqrt(np.mean(res ** 2))),
            "max_abs_residual_ms": float(np.max(np.abs(res))), "n_untimed": int((~timed).sum()),
            "spurious_video": self.spurious_video.tolist(), "spurious_mocap": self.spurious_mocap.tolist(),
            "first_video_frame": self.sync.first, "last_video_frame": self.sync.last,
            "candidates": self.candidates, "warnings": self.warnings,
        }


def synchronise(video_onsets, mocap_onsets, fps: float, rate: float, scorer=None,
                max_drift_ppm: float = 1000.0, rel_tol: float = 1.5, shift: int | None = None,
                video_leading: float | None = None, mocap_leading: float | None = None,
                period_from_mocap: bool = False, video_edges=None, mocap_edges=None,
                drift_claim_ppm: float = 20.0) -> SyncResult:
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
    video_edges, mocap_edges : (K, 4) float, optional
        The switch-on and switch-off intervals of every flash (:func:`video_edges`,
        :func:`mocap_edges`; rows in the order of the onsets, a leading flash first).
        With both, the matched flashes' edges give the fit
        (:func:`pop3d.calib.syncfit.fit_edges`): the mean of the lines through every
        edge weighted by what clocks do (a Gaussian prior on the drift), with its
        1-sigma; the drift is identified when 3 x that 1-sigma is within
        ``drift_claim_ppm`` (a warning says when not).

    Returns
    -------
    SyncResult
    """
    v_on, m_on, lead_v, lead_m = _with_leading(video_onsets, video_leading, mocap_onsets, mocap_leading)
    untimed = _untimed_onsets(video_edges, mocap_edges, v_on, m_on)
    cen_v, cen_m = (lead_v, lead_m) if untimed is None else (lead_v | untimed[0], lead_m | untimed[1])
    im, pm, _ = grid_index(m_on)
    iv, pv, _ = grid_index(v_on, pm / rate * fps if period_from_mocap else None)
    ratio = pm / pv
    span = max(float(np.ptp(v_on[iv >= 0])), 1.0)
    quantisation_ppm = 1.5e6 / span if period_from_mocap else 0.0  # whole-frame onsets move the period
    if abs(ratio * fps / rate - 1) * 1e6 > max_drift_ppm + quantisation_ppm:
        raise Pop3dError(f"flash period is {pv / fps:.3f} s in the video but {pm / rate:.3f} s in the "
                         f"mo-cap: wrong --fps/rate or not the same LED")
    gv, gm, cv, cm = v_on[iv >= 0], m_on[im >= 0], cen_v[iv >= 0], cen_m[im >= 0]
    lv, lm = lead_v[iv >= 0], lead_m[im >= 0]
    nv, nm = iv[iv >= 0], im[im >= 0]
    cands = []
    for d in range(int(nm.min() - nv.max()), int(nm.max() - nv.min()) + 1):
        common, jv, jm = np.intersect1d(nv + d, nm, return_indices=True)
        fit = ~cv[jv] & ~cm[jm]  # a switch-on the frames around contradict is matched, its onset not fitted
        if fit.sum() < 2:  # unless too few would be left: the edges still leave it out of the line
            fit = ~lv[jv] & ~lm[jm]
        if common.size < 3 or fit.sum() < 2:
            continue
        a, b, keep = fit_pairs(gv[jv[fit]], gm[jm[fit]])
        res = (gm[jm[fit]] - (a + b * gv[jv[fit]]))[keep]
        cands.append({"shift": d, "n_pairs": int(keep.sum() + (~fit).sum()),
                      "rms_ms": float(np.sqrt(np.mean(res ** 2)) / rate * 1e3), "a": a, "b": b,
                      "jv": jv[fit][keep], "jm": jm[fit][keep],
                      "untimed": (((cv[jv] & ~lv[jv]) | (cm[jm] & ~lm[jm]))[fit])[keep], "span": (int(nv[jv].min()), int(nv[jv].max())),
                      "jv_e": np.concatenate([jv[~fit], jv[fit][keep]]),
                      "jm_e": np.concatenate([jm[~fit], jm[fit][keep]]),
                      "dropped": np.stack([gv[jv[fit][~keep]], (gm[jm[fit]] - (a + b * gv[jv[fit]]))[~keep]], 1)})
    if shift is not None:
        cands = [c for c in cands if c["shift"] == shift]
        if not cands:
            raise Pop3dError(f"shift {shift} leaves fewer than 3 matched flashes")
    if not cands:
        raise Pop3dError(f"the flash trains do not overlap (video {len(gv)}, mo-cap {len(gm)} flashes)")
    if period_from_mocap:
        cands = [bound_drift(c, gv, gm, fps, rate, max_drift_ppm) for c in cands]
    edges = None
    if untimed is not None:
        ev, em = np.asarray(video_edges, float).reshape(-1, 4), np.asarray(mocap_edges, float).reshape(-1, 4)
        edges = (ev[iv >= 0], em[im >= 0], max_drift_ppm, drift_claim_ppm)
    out = _choose(cands, gv, gm, nv, nm, fps, rate, scorer, rel_tol, v_on[iv < 0], m_on[im < 0], edges)
    if untimed is not None and (untimed[0] & ~lead_v).any():
        out.warnings.append("the switch-on of the flash(es) at video frame(s) "
                            + ", ".join(f"{v:.0f}" for v in v_on[untimed[0] & ~lead_v])
                            + " is not timed: the frames around it are not one partly lit frame next to wholly "
                            "lit ones (a bird over the LED?)")
    return out


def _untimed_onsets(video_edges, mocap_edges, v_on, m_on):
    """(video, mo-cap) masks of the flashes (leading ones included) whose switch-on edge is NaN (not
    timed: lit at the start, or contradicted by the frames around it, see
    :func:`pop3d.calib.flashedges.video_edges`); None without edges."""
    if video_edges is None or mocap_edges is None:
        return None
    ev, em = np.asarray(video_edges, float).reshape(-1, 4), np.asarray(mocap_edges, float).reshape(-1, 4)
    if len(ev) != len(v_on) or len(em) != len(m_on):
        raise ValueError(f"edges for {len(ev)} / {len(em)} flashes, onsets for {len(v_on)} / {len(m_on)}")
    return ~np.isfinite(ev[:, 0]), ~np.isfinite(em[:, 0])


def _with_leading(v_on, v_lead, m_on, m_lead):
    """Onsets with the censored leading flashes prepended, and their censored masks."""
    v_on, m_on = np.asarray(v_on, float), np.asarray(m_on, float)
    cv, cm = np.zeros(v_on.size, bool), np.zeros(m_on.size, bool)
    if v_lead is not None:
        v_on, cv = np.concatenate([[v_lead], v_on]), np.concatenate([[True], cv])
    if m_lead is not None:
        m_on, cm = np.concatenate([[m_lead], m_on]), np.concatenate([[True], cm])
    return v_on, m_on, cv, cm


def _choose(cands, gv, gm, nv, nm, fps, rate, scorer, rel_tol, spur_v, spur_m, edges=None) -> SyncResult:
    most = max(c["n_pairs"] for c in cands)
    pool = [c for c in cands if c["n_pairs"] >= max(3, most // 2)]
    rivals = rivals_on_edges(pool, edges, fps, rate) if edges is not None else []
    if not rivals:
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
    if len(c["dropped"]):
        warnings.append(f"{len(c['dropped'])} matched flash(es) left out of the fit: timed "
                        + ", ".join(f"{r * 1e3 / rate:+.0f} ms off the others at video frame {v:.0f}"
                                    for v, r in c["dropped"])
                        + " (a bird over the LED, or a dropped frame)")
    if edges is not None:
        c, fit, boxes = fit_candidate_on_edges(c, edges, fps, rate, warnings)
        if fit is not None:
            out = _result(c, gv, gm, nv, fps, rate, cands, ambiguous, warnings, spur_v, spur_m)
            out.edge_boxes, out.edge_fit, out.drift_claim_ppm = boxes, fit, edges[3]
            return out
    if c.get("drift_fixed"):
        warnings.append(f"the matched flashes span {np.ptp(gv[c['jv']]) / fps:.1f} s: too short to measure the "
                        "clock drift within the bound, so the nominal rates are used (drift 0) and only the "
                        "offset is fitted")
        return _result(c, gv, gm, nv, fps, rate, cands, ambiguous, warnings, spur_v, spur_m)
    a, b, e = feasible_centre(gv[c["jv"]], gm[c["jm"]], c["a"], c["b"])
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
    v_grid = np.where(c["untimed"], (gm[jm] - a) / b, gv[jv])  # an untimed onset: where the map puts the mo-cap's
    (v0, pv), *_ = np.linalg.lstsq(A, v_grid, rcond=None)
    grid = np.arange(c["span"][0], c["span"][1] + 1)
    video = np.maximum(np.ceil(v0 + grid * pv), 0).astype(np.int64)  # first frame at/after each onset
    sync = SyncMap(video, a + b * video.astype(np.float64))
    res_ms = (gm[jm] - (a + b * gv[jv])) / rate * 1e3
    warnings.append(f"video frames before {video[0]} and after {video[-1]} lie outside the flashes: the written "
                    "SyncArray's end pairs there are extrapolated on the fitted map")
    table = [{k: v for k, v in x.items() if k in ("shift", "n_pairs", "rms_ms", "score")} for x in cands]
    out = SyncResult(sync, a, b, fps, rate, c["shift"], np.stack([gv[jv], gm[jm]], axis=1), res_ms,
                     ambiguous, table, spur_v, spur_m, int(grid.size - c["n_pairs"]), warnings)
    out.untimed = c["untimed"]
    return out
