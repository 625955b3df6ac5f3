"""The steps of ``pop3d assemble``: intrinsics, mo-cap import, sync and extrinsics per camera.

Each step returns its result and a :class:`StepReport` (figures, warnings) and
raises :class:`~pop3d.errors.EmptyResultError` with the reason when its result
is not good enough to build a sequence on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np

from ..errors import EmptyResultError, Pop3dError

if TYPE_CHECKING:
    from ..mocap import MocapData

__all__ = ["StepReport", "Limits", "intrinsics_step", "mocap_step", "sync_step", "sync_on_signal",
           "extrinsics_step", "MocapImport", "mocap_flashes"]


@dataclass
class Limits:
    """What a step must reach to be accepted (px, ms, ppm, shares of the image).

    ``max_drift_ppm`` is what clocks can drift (a hard bound); the drift is identified when
    ``drift_claim_sigmas`` times its 1-sigma (the flashes', or with the markers in the video
    theirs combined) is within ``drift_claim_ppm``; otherwise it is still the estimate, with
    its 1-sigma, the clocks' prior weighing in.
    ``sync_warn_ms`` is how far the map may be off at a flash before the markers' timing of
    it is warned about. ``exposure`` is the video's exposure as a share of the frame period (1: the
    shutter is open the whole frame), for timing the partly lit frames.
    """

    board_rms_px: float = 1.0
    board_coverage: float = 0.3
    min_flashes: int = 3
    flash_residual_ms: float = 25.0
    max_drift_ppm: float = 200.0
    click_rms_px: float = 3.0
    click_ransac_px: float = 8.0
    min_clicks: int = 6
    click_coverage_warn: float = 0.15
    lag_agree_ms: float = 20.0
    centre_sd_warn_mm: float = 10.0
    drift_claim_ppm: float = 20.0
    drift_claim_sigmas: float = 3.0
    sync_warn_ms: float = 2.0
    exposure: float = 1.0


@dataclass
class StepReport:
    """One step's figures (JSON-ready) and warnings, for one camera or the whole trial."""

    step: str
    camera: str | None
    figures: dict
    warnings: list = field(default_factory=list)

    def as_dict(self) -> dict:
        """JSON-ready."""
        return {"step": self.step, "camera": self.camera, **self.figures, "warnings": list(self.warnings)}

    def line(self) -> str:
        """One line for the terminal."""
        f = self.figures
        who = f"{self.step} {self.camera}" if self.camera else self.step
        keys = {"intrinsics": ("n_views", "rms_px", "coverage", "fx", "cx", "cy"),
                "mocap": ("birds", "n_frames", "rate", "seen_fraction_min", "longest_gap_frames"),
                "sync": ("led_box", "n_video_flashes", "n_mocap_flashes", "n_pairs", "max_abs_residual_ms",
                         "n_edges", "edge_window_ms", "drift_ppm", "drift_sd_ppm", "drift_identified",
                         "flash_drift_halfwidth_ppm",
                         "marker_drift_ppm", "marker_drift_sd_ppm", "offset_s", "click_lag_ms", "offset_moved_ms",
                         "marker_lag_ms", "marker_lag_sd_ms", "marker_sync_bound_ms", "flash_edge_miss_ms"),
                "extrinsics": ("n_clicks", "n_blobs", "n_inliers", "rms_px", "image_coverage",
                               "centre_mm", "centre_sd_mm", "marker_centre_shift_mm", "marker_centre_shift_sd_mm")}[self.step]
        return who + ": " + ", ".join(f"{k} {_fmt(f[k])}" for k in keys if k in f)


def _fmt(v) -> str:
    if v is None:
        return "not claimed"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + " ".join(_fmt(x) for x in v) + "]"
    return str(v)


# ----------------------------------------------------------------------------- intrinsics
def intrinsics_step(board_dir, name: str, spec, limits: Limits):
    """ChArUco intrinsics of one camera from its board views; returns (Camera with zero pose, report)."""
    from ..calib import charuco
    from ..camera import Camera

    dets, size, n = charuco.detect_source(board_dir, spec)
    try:
        res = charuco.calibrate_intrinsics(dets, spec, size, source=board_dir)
    except EmptyResultError:
        raise
    except Pop3dError as exc:
        raise EmptyResultError(f"intrinsics {name}: {exc}") from None
    cam = Camera(res.K, res.dist, np.zeros(3), np.zeros(3), res.size, name)
    rep = StepReport("intrinsics", name, {
        "n_looked_at": n, "n_views": len(res.used), "n_rejected": len(res.rejected), "rms_px": float(res.rms),
        "coverage": float(res.coverage), "fx": float(res.K[0, 0]), "fy": float(res.K[1, 1]),
        "cx": float(res.K[0, 2]), "cy": float(res.K[1, 2]), "size": list(res.size)})
    if res.rms > limits.board_rms_px:
        raise EmptyResultError(f"intrinsics {name}: board RMS {res.rms:.2f} px is above {limits.board_rms_px} px "
                               f"({board_dir}: blurred views or the wrong --board/--square-mm?)")
    if res.coverage < limits.board_coverage:
        raise EmptyResultError(f"intrinsics {name}: the board views cover {100 * res.coverage:.0f}% of the image "
                               f"(need {100 * limits.board_coverage:.0f}%); add views near the edges and corners")
    if res.coverage < 0.6:
        rep.warnings.append(f"board views cover only {100 * res.coverage:.0f}% of the image")
    return cam, rep


# ----------------------------------------------------------------------------- mo-cap
@dataclass
class MocapImport:
    """The imported mo-cap: file data, marker assignment, templates, sync object columns."""

    mocap: object
    assignment: object
    templates: dict
    sync_columns: list
    sync_object: str


def _longest_run(missing: np.ndarray) -> int:
    """Longest run of True along axis 0 of a (T,) bool array."""
    if not missing.any():
        return 0
    d = np.diff(np.concatenate([[0], missing.astype(np.int8), [0]]))
    return int((np.flatnonzero(d == -1) - np.flatnonzero(d == 1)).max())


def _sync_object(mocap, unassigned, name: str | None):
    from ..sync_markers import sync_columns

    if name:
        return name, sync_columns(mocap.labels, name)
    subjects = list(dict.fromkeys(lab.split(":")[0] if ":" in lab else lab.rsplit("_", 1)[0] for lab in unassigned))
    best = None
    for subj in subjects:
        cols = sync_columns(mocap.labels, subj)
        count = np.isfinite(mocap.points[:, cols]).all(-1).sum(-1)
        changes = int(np.count_nonzero(np.diff(count)))
        if np.ptp(count) >= 1 and (best is None or changes > best[2]):
            best = (subj, cols, changes)
    if best is None:
        raise EmptyResultError("mo-cap: no sync object (no labels outside the birds whose marker count "
                               "changes); pass --sync-object NAME")
    return best[0], best[1]


def mocap_step(path, species, limits: Limits, sync_object: str | None = None, calm_window: int = 100,
               mapping=None):
    """Read the mo-cap export, assign markers to birds (by name, or ``mapping`` label -> (bird, marker),
    see :func:`pop3d.mocap.assign.read_mapping`), build templates; returns (MocapImport, report)."""
    from ..mocap.assign import assign_markers, build_templates
    from ..mocap.importers import read_mocap

    mocap = read_mocap(path)
    try:
        assignment = assign_markers(mocap.labels, species, mapping)
    except Pop3dError as exc:
        raise EmptyResultError(f"mo-cap {path}: {exc}") from None
    templates = build_templates(mocap, assignment, min(calm_window, mocap.n_frames))
    n_markers = len(assignment.markers)
    no_tmpl = [b for b, t in templates.items() if len(t) < n_markers]
    if no_tmpl:
        raise EmptyResultError(f"mo-cap {path}: no complete marker template for {', '.join(no_tmpl)} (a marker "
                               "is missing from the file, or never seen with the others)")
    name, cols = _sync_object(mocap, assignment.unassigned, sync_object)
    seen, gaps = {}, {}
    for b, bird in enumerate(assignment.birds):
        idx = assignment.index[b]
        miss = ~np.isfinite(mocap.points[:, idx]).all(-1)  # (T, M)
        seen[bird] = float(1 - miss.mean())
        gaps[bird] = max(_longest_run(miss[:, m]) for m in range(miss.shape[1]))
    rep = StepReport("mocap", None, {
        "file": str(path), "birds": list(assignment.birds), "n_frames": int(mocap.n_frames), "rate": float(mocap.rate),
        "first_frame": int(mocap.first_frame), "sync_object": name, "unassigned": list(assignment.unassigned),
        "seen_fraction": seen, "seen_fraction_min": min(seen.values()), "longest_gap_frames": max(gaps.values()),
        "longest_gap_by_bird": gaps})
    for bird, g in gaps.items():
        if g > mocap.rate:
            rep.warnings.append(f"bird {bird}: a marker is missing for {g} frames in a row ({g / mocap.rate:.1f} s)")
    return MocapImport(mocap, assignment, templates, cols, name), rep


# ----------------------------------------------------------------------------- sync
def _mocap(mi: MocapImport) -> MocapData:
    """The imported mo-cap data of ``mi``."""
    return cast("MocapData", mi.mocap)


def _mocap_count(mi: MocapImport):
    """The sync object's marker count per mo-cap row and its lit / dark levels."""
    from ..calib import ledsync

    count = ledsync.mocap_marker_count(_mocap(mi).points[:, mi.sync_columns])
    on, off = int(count.max()), int(np.median(count))
    if on <= off:
        raise EmptyResultError(f"mo-cap: the sync object {mi.sync_object!r} never shows more markers than usual "
                               "(no LED flash in the mo-cap)")
    return count, on, off


def mocap_flashes(mi: MocapImport):
    """Flash onsets in the mo-cap (frames), the onset of a flash lit at its start (or None), and the
    median lit run (frames), from the sync object's marker count."""
    from ..calib import ledsync

    count, on, off = _mocap_count(mi)
    m_on = ledsync.detect_mocap_flashes(count, _mocap(mi).frames, on, off)
    lit = count > (on + off) / 2
    m_lead = _mocap(mi).frames[0] - 0.5 if lit[0] else None
    d = np.diff(np.concatenate([[0], lit.astype(np.int8), [0]]))
    runs = np.flatnonzero(d == -1) - np.flatnonzero(d == 1)
    return m_on, m_lead, float(np.median(runs)) if runs.size else 0.0


def _mocap_sync_flashes(mi: MocapImport, name: str, limits: Limits):
    """The mo-cap's flash edges (FlashEdges), its onsets with a leading flash first, the median lit run."""
    from ..calib import ledsync

    _, _, lit_m = mocap_flashes(mi)
    count, on, off = _mocap_count(mi)
    me = ledsync.mocap_edges(count, _mocap(mi).frames, on, off)
    with_lead = me.onsets if me.leading is None else np.concatenate([[me.leading], me.onsets])
    if with_lead.size < limits.min_flashes:
        raise EmptyResultError(f"sync {name}: only {with_lead.size} flash(es) in the mo-cap (need "
                               f"{limits.min_flashes}); record longer or flash more often")
    return me, with_lead, lit_m


def sync_step(video, name: str, mi: MocapImport, led_box, limits: Limits, threshold: float = 30.0):
    """LED sync of one video with the mo-cap; returns (SyncResult, signal, report).

    ``led_box`` is ``"auto"`` or (x, y, w, h); the LED's brightness in it is synchronised
    by :func:`sync_on_signal`.
    """
    from ..calib import ledsync

    fps = ledsync.video_fps(video)
    rate = _mocap(mi).rate
    _, with_lead, lit_m = _mocap_sync_flashes(mi, name, limits)
    _, pm, _ = ledsync.grid_index(with_lead)
    if led_box == "auto":  # the edges are timed on the LED's own block (linear in the lit share)
        found = ledsync.find_led_box(video, threshold, pm / rate * fps, lit_m / rate * fps)
        box, signal, timing = found.box, found.signal, found.edge_signal
    else:  # a drawn box: timed on its best block too, as a found box is
        found = ledsync.led_in_box(video, led_box)
        box, signal, timing = tuple(int(v) for v in led_box), found.signal, found.edge_signal
    res, rep = sync_on_signal(timing, fps, name, mi, limits, threshold, box)
    return res, signal, rep


def sync_on_signal(signal, fps: float, name: str, mi: MocapImport, limits: Limits, threshold: float = 30.0,
                   box=None):
    """LED sync of a video's LED brightness ``signal`` ((F,) max pixel value in the box per frame) with the
    mo-cap at the video rate ``fps``; returns (SyncResult, report).

    The video flashes are put on the mo-cap's flash period; the line is fitted on the switch-on and
    switch-off of every matched flash (partly lit video frames time them below a frame, the mo-cap
    rows to one row), the drift the mean of the lines through those edges weighted by what clocks do
    (:func:`pop3d.calib.syncfit.drift_posterior`), within ``limits.max_drift_ppm``, reported with its
    1-sigma and whether it is identified (see :func:`_drift_figures`).
    """
    from ..calib import ledsync

    rate = _mocap(mi).rate
    me, with_lead, _ = _mocap_sync_flashes(mi, name, limits)
    ve = ledsync.video_edges(signal, threshold, limits.exposure)
    v_on, v_lead = ve.onsets, ve.leading
    n_seen = int(np.isfinite(ve.edges[:, [0, 2]]).sum())
    short = n_seen >= 8 and ve.clean_share > 1 - limits.exposure + 0.25  # more clean steps than the shutter allows
    try:
        res = ledsync.synchronise(v_on, me.onsets, fps, rate, max_drift_ppm=limits.max_drift_ppm,
                                  video_leading=v_lead, mocap_leading=me.leading, period_from_mocap=True,
                                  video_edges=ve.edges, mocap_edges=me.edges,
                                  drift_claim_ppm=0.0 if short else limits.drift_claim_ppm)
    except EmptyResultError:
        raise
    except Pop3dError as exc:
        raise EmptyResultError(f"sync {name} (LED box {box}): {exc}") from None
    summ = res.summary()
    chosen = next(c for c in res.candidates if c["shift"] == res.shift)
    summ["n_pairs"] = int(chosen["n_pairs"])  # matched flashes, a flash lit at the start included
    rep = StepReport("sync", name, {
        "led_box": None if box is None else list(box), "n_video_flashes": int(v_on.size + (v_lead is not None)),
        "n_mocap_flashes": int(with_lead.size), "n_pairs": summ["n_pairs"], "shift": res.shift,
        "max_abs_residual_ms": summ["max_abs_residual_ms"], "rms_ms": summ["rms_ms"],
        "drift_ppm": float(res.drift_ppm), "offset_s": float(res.offset_s),
        "spurious_video": summ["spurious_video"], "filled": summ["filled"], "n_edges": int(len(res.edge_boxes))})
    _edge_figures(rep, res)
    rep.figures["clean_edge_share"] = ve.clean_share
    if short:
        rep.warnings.append(f"{100 * ve.clean_share:.0f}% of the LED edges show no partly lit frame: the exposure is "
                            f"shorter than the {limits.exposure:g} of a frame assumed (about {1 - ve.clean_share:.2f}); "
                            "the edges are timed wrongly, the drift is not identified")
    rep.warnings += [w for w in res.warnings if "outside the flashes" not in w]
    _drift_figures(rep, res, float(np.ptp(with_lead)) / rate, limits)
    if summ["n_pairs"] < limits.min_flashes:
        raise EmptyResultError(f"sync {name}: {summ['n_pairs']} flashes matched (need {limits.min_flashes}); "
                               f"check the LED box {box}")
    if summ["max_abs_residual_ms"] > limits.flash_residual_ms:
        raise EmptyResultError(f"sync {name}: a flash is {summ['max_abs_residual_ms']:.1f} ms off the fit (limit "
                               f"{limits.flash_residual_ms} ms); is the LED box {box} on the LED?")
    if abs(res.drift_ppm) > limits.max_drift_ppm + 1e-6:
        raise EmptyResultError(f"sync {name}: drift {res.drift_ppm:.0f} ppm is more than clocks drift "
                               f"({limits.max_drift_ppm:.0f} ppm)")
    if res.ambiguous:
        rep.warnings.append("the whole-period shift is ambiguous; checked against the clicks below")
    return res, rep


def _edge_figures(rep: StepReport, res) -> None:
    """The LED edges' figures: the window of offsets they allow (ms around the fit) and the drift range."""
    win = res.edge_window()
    if win is not None:
        rep.figures["edge_window_ms"] = [(w - res.a) / res.rate * 1e3 for w in win]
    if res.edge_fit is not None:
        rep.figures.update(flash_drift_halfwidth_ppm=float(res.edge_fit.drift_halfwidth_ppm),
                           flash_drift_sd_ppm=float(res.edge_fit.drift_sd_ppm))


def _drift_figures(rep: StepReport, res, span_s: float, limits: Limits) -> None:
    """Drift in the report: always the estimate (``drift_ppm``, the edges' lines weighted by what clocks do),
    its 1-sigma (``drift_sd_ppm``) and whether the flashes identify it (``drift_identified``:
    ``limits.drift_claim_sigmas`` x the 1-sigma within ``limits.drift_claim_ppm``).

    ``drift_bound_ppm`` is that many 1-sigmas, ``sync_bound_ms`` what they allow at the far end of the
    flashes from their middle. Not identified, a warning says how far the drift is known.
    """
    from ..calib.syncfit import CLOCK_PRIOR_SD_PPM

    sd = float(res.drift_sd_ppm)
    bound = limits.drift_claim_sigmas * sd
    ok = bool(res.drift_identified) and bound <= limits.drift_claim_ppm
    rep.figures.update(drift_ppm=float(res.drift_ppm), drift_sd_ppm=sd, drift_identified=ok,
                       drift_prior_sd_ppm=CLOCK_PRIOR_SD_PPM, drift_bound_ppm=float(bound), drift_from="flashes",
                       sync_bound_ms=float(bound * 1e-6 * span_s / 2 * 1e3))
    if not ok:
        rep.warnings.append(f"drift not identified from these flashes: {res.drift_ppm:+.0f} +- {sd:.0f} ppm (1 sigma, "
                            f"with what clocks do: 0 +- {CLOCK_PRIOR_SD_PPM:g} ppm), "
                            f"+-{rep.figures['sync_bound_ms']:.1f} ms at {limits.drift_claim_sigmas:g} sigma over the "
                            "flashes' span. Record longer, or use --markers-in-video")


# ----------------------------------------------------------------------------- extrinsics
def click_points(mi: MocapImport, clicks, video_to_mocap):
    """3D positions of clicked markers at their video frames.

    Parameters
    ----------
    clicks : list of (frame, subject, marker, x, y) of one camera.
    video_to_mocap : callable (N,) video frames -> (N,) mo-cap frames.

    Returns
    -------
    frames (N,) int, px (N, 2), X (N, 3) world mm (NaN where unknown), cols (N,) mo-cap columns.
    """
    from ..calib.synccheck import interpolate_points

    a = mi.assignment
    frames = np.array([int(c[0]) for c in clicks], dtype=np.int64)
    px = np.array([[float(c[3]), float(c[4])] for c in clicks]).reshape(-1, 2)
    cols = []
    for _frame, subj, mk, *_ in clicks:
        if subj not in a.birds or mk not in a.markers:
            raise EmptyResultError(f"clicks: {subj}:{mk} is no marker of the mo-cap's birds ({', '.join(a.birds)})")
        cols.append(int(a.index[a.birds.index(subj), a.markers.index(mk)]))
    cols = np.array(cols, dtype=np.int64)
    mf = video_to_mocap(frames.astype(np.float64))
    pts = interpolate_points(mi.mocap.points[:, cols], mi.mocap.first_frame, mf)  # (N, N, 3)
    X = pts[np.arange(cols.size), np.arange(cols.size)]
    return frames, px, X, cols


def centre_sd_mm(cam, X, sigma_px: float) -> float:
    """1-sigma uncertainty of a camera's centre (mm, root of the covariance trace) from PnP on ``X`` (N, 3)
    with ``sigma_px`` image noise, by linearising the projections in (rvec, tvec)."""
    from ..camera import Camera

    p0 = np.concatenate([np.ravel(cam.rvec), np.ravel(cam.tvec)])
    steps = np.array([1e-6] * 3 + [1e-3] * 3)

    def at(p):
        return Camera(cam.K, cam.dist, p[:3], p[3:], cam.size, cam.name)

    base = at(p0)
    J = np.empty((2 * len(X), 6))
    Jc = np.empty((3, 6))
    for i in range(6):
        q = p0.copy()
        q[i] += steps[i]
        moved = at(q)
        J[:, i] = ((moved.project(X) - base.project(X)) / steps[i]).ravel()
        Jc[:, i] = (moved.center - base.center) / steps[i]
    try:
        cov = np.linalg.inv(J.T @ J) * sigma_px ** 2
    except np.linalg.LinAlgError:
        return float("inf")
    return float(np.sqrt(np.trace(Jc @ cov @ Jc.T)))


def extrinsics_step(cam, mi: MocapImport, clicks, video_to_mocap, limits: Limits):
    """Pose of one camera from its clicks on mo-cap markers; returns (Camera, (px, X), report)."""
    from ..calib import extrinsics

    if len(clicks) < limits.min_clicks:
        raise EmptyResultError(f"extrinsics {cam.name}: {len(clicks)} clicks (need {limits.min_clicks})")
    frames, px, X, _ = click_points(mi, clicks, video_to_mocap)
    ok = np.isfinite(X).all(1)
    if ok.sum() < limits.min_clicks:
        raise EmptyResultError(f"extrinsics {cam.name}: {int(ok.sum())} clicks fall where the marker is tracked and "
                               f"synchronised (need {limits.min_clicks})")
    a = mi.assignment
    volume = mi.mocap.points[:, a.index[a.index >= 0]].reshape(-1, 3)
    try:
        res = extrinsics.solve_extrinsics(X[ok], px[ok], cam.K, cam.dist, cam.size, limits.click_ransac_px, volume)
    except EmptyResultError:
        raise
    except Pop3dError as exc:
        raise EmptyResultError(f"extrinsics {cam.name}: {exc}") from None
    out = res.camera(cam)
    rep = StepReport("extrinsics", cam.name, {
        "n_clicks": len(clicks), "n_inliers": int(res.inliers.sum()), "rms_px": float(res.rms_px),
        "image_coverage": float(res.image_coverage), "volume_coverage": float(res.volume_coverage),
        "centre_mm": [round(float(v), 2) for v in res.center]})
    sd = centre_sd_mm(out, X[ok][res.inliers], max(float(res.rms_px), 0.5))
    rep.figures["centre_sd_mm"] = sd
    if sd > limits.centre_sd_warn_mm:
        rep.warnings.append(f"the pose is poorly determined by these clicks: camera centre +-{sd:.0f} mm (1 sigma); "
                            "click markers over more of the image, nearer and farther from the camera")
    if res.inliers.sum() < limits.min_clicks or res.rms_px > limits.click_rms_px:
        raise EmptyResultError(f"extrinsics {cam.name}: {int(res.inliers.sum())} clicks fit, RMS {res.rms_px:.1f} px "
                               f"(need {limits.min_clicks} within {limits.click_rms_px} px): wrong clicks or sync?")
    if res.image_coverage < limits.click_coverage_warn:
        rep.warnings.append(f"the clicks cover {100 * res.image_coverage:.1f}% of the image: click markers all "
                            "over the image (and the recording) for a reliable pose")
    return out, (px[ok], X[ok]), rep
