"""Rigid-body poses of every bird from mo-cap markers, and their value at video times.

``fit_poses`` fits each body's marker template (``<bird>.mp``) to the measured
markers in every mo-cap frame (:func:`pop3d.pipeline.kabsch.kabsch`, 3 markers
suffice) and keeps the fit residual as a quality signal.

``poses_at_video_frames`` maps each video frame to a fractional mo-cap frame
through the camera's :class:`pop3d.sync.SyncMap` (linear between flashes) and
interpolates the pose there: translation linearly, rotation by SLERP, instead of
rounding to the nearest 10 ms mo-cap frame as the reference does. A video frame
gets NaN when

* it lies before the first or after the last flash (no sync; ``outside="linear"``
  extrapolates the nearest segment's rate, up to ``limit`` frames),
* its mo-cap time is outside the recorded mo-cap frames, or
* either neighbouring mo-cap pose is missing (no interpolation across gaps).
"""

from __future__ import annotations

import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..errors import Pop3dError
from ..geometry import matrix_to_quat, quat_to_matrix, slerp
from .kabsch import kabsch, marker_distance_deviation

__all__ = ["PoseSeries", "PoseFits", "fit_poses", "poses_at_video_frames", "video_to_mocap", "smooth_poses",
           "suspect_fits", "drop_suspect", "template_markers", "marker_labels"]


@dataclass
class PoseSeries:
    """Poses of B birds x NB rigid bodies over T frames (mo-cap or video).

    Attributes
    ----------
    birds : list of str, (B,) bird IDs
    bodies : list of str, (NB,) body prefixes in species order (``bp``, ``hd``)
    frames : (T,) float64
        Mo-cap frame numbers (for fitted poses) or video frame indices (after
        :func:`poses_at_video_frames`).
    R : (T, B, NB, 3, 3) float64, body -> world rotation; NaN = no pose
    t : (T, B, NB, 3) float64, world mm; NaN = no pose
    residual : (T, B, NB) float64, RMS marker fit residual, mm
    n_markers : (T, B, NB) int64, markers used in the fit
    mocap_time : (T,) float64, fractional mo-cap frame of each row (= frames for mo-cap poses)
    problems : list of str, warnings found while fitting (all-NaN bodies ...)
    deviation : (T, B, NB) float64 or None
        Largest |inter-marker distance - template| of each fit's markers, mm (NaN: fewer
        than 2 markers seen; :func:`pop3d.pipeline.kabsch.marker_distance_deviation`), a QA
        signal kept with the fits so that QA need not read the raw markers again; None for
        poses at video frames and for poses files written before it was kept.
    """

    birds: list
    bodies: list
    frames: np.ndarray
    R: np.ndarray
    t: np.ndarray
    residual: np.ndarray
    n_markers: np.ndarray
    mocap_time: np.ndarray | None = None
    problems: list = field(default_factory=list)
    deviation: np.ndarray | None = None

    @property
    def valid(self) -> np.ndarray:
        """(T, B, NB) bool: pose known."""
        return np.isfinite(self.t[..., 0])

    def summary(self) -> dict:
        """Counts and residual percentiles for ``--json`` output."""
        res = self.residual[np.isfinite(self.residual)]
        return {
            "frames": int(len(self.frames)), "birds": list(self.birds), "bodies": list(self.bodies),
            "valid_fraction": float(self.valid.mean()) if self.valid.size else 0.0,
            "three_marker_fits": int((self.n_markers == 3).sum()),
            "residual_mm_median": float(np.median(res)) if res.size else None,
            "residual_mm_p99": float(np.percentile(res, 99)) if res.size else None,
            "problems": list(self.problems),
        }


@dataclass
class PoseFits:
    """The fits of a :class:`PoseSeries` without its rotations and translations (what
    :func:`pop3d.qa.mocapqa.mocap_quality` needs; read by ``Workspace.read_pose_fits``).

    Attributes
    ----------
    birds, bodies : list of str, (B), (NB)
    frames : (T,) float64, mo-cap frame numbers
    residual : (T, B, NB) float64, RMS marker fit residual, mm
    problems : list of str
    deviation : (T, B, NB) float64 mm or None (see :class:`PoseSeries`)
    """

    birds: list
    bodies: list
    frames: np.ndarray
    residual: np.ndarray
    problems: list
    deviation: np.ndarray | None = None


def marker_labels(mocap_labels, bird: str, marker: str) -> str | None:
    """The mo-cap label of one bird's marker (``452_0107_hd1`` or ``452_0107:hd1``), or None."""
    for cand in (f"{bird}_{marker}", f"{bird}:{marker}", f"{bird}_{bird}:{marker}"):
        if cand in mocap_labels:
            return cand
    return None


def template_markers(template: dict, bird: str, markers, source: str = "") -> np.ndarray:
    """(M, 3) template positions of ``markers`` (names like ``hd1``), body mm.

    ``template`` maps marker names, with or without the ``<bird>_`` prefix, to (3,) mm.
    A missing marker raises :class:`Pop3dError` naming the bird and marker.
    """
    out = np.empty((len(markers), 3))
    for j, m in enumerate(markers):
        for key in (m, f"{bird}_{m}"):
            if key in template:
                out[j] = np.asarray(template[key], dtype=np.float64).reshape(3)
                break
        else:
            where = f" ({source})" if source else ""
            raise Pop3dError(f"marker template of bird {bird}{where} has no marker {m!r}; "
                             f"it has {sorted(template)}")
    return out


def fit_poses(mocap, templates: dict, species, birds=None, min_markers: int = 3) -> PoseSeries:
    """Fit every rigid body of every bird in every mo-cap frame.

    Parameters
    ----------
    mocap : pop3d.mocap.MocapData
        Marker trajectories, (T, M, 3) world mm, NaN = not seen.
    templates : dict
        Bird ID -> marker template (``{marker name: (3,) body mm}``, as read from ``<bird>.mp``).
    species : pop3d.species.Species
    birds : list of str, optional
        Birds to fit (default: the keys of ``templates``).
    min_markers : int
        Fewest markers per fit (3 or more).

    Returns
    -------
    PoseSeries with ``frames`` = the mo-cap file's frame numbers.
    """
    birds = list(templates) if birds is None else list(birds)
    bodies = [b.prefix for b in species.bodies]
    T, B, NB = mocap.n_frames, len(birds), len(bodies)
    R = np.empty((T, B, NB, 3, 3))  # every (bird, body) is filled below
    t = np.empty((T, B, NB, 3))
    res = np.empty((T, B, NB))
    dev = np.empty((T, B, NB))
    n = np.empty((T, B, NB), np.int64)
    jobs = _body_jobs(mocap, templates, species, birds)
    problems = []  # in bird, body order

    def fit(job):
        measured = mocap.select(job[3])
        return kabsch(job[2], measured, min_markers=min_markers), marker_distance_deviation(job[2], measured)

    # two bodies at a time: the batched SVD releases the GIL (each fit is independent: same numbers)
    with ThreadPoolExecutor(min(2, os.cpu_count() or 1)) as pool:
        for (bi, k, _, _, why), (f, d) in zip(jobs, pool.map(fit, jobs)):
            R[:, bi, k], t[:, bi, k], res[:, bi, k], n[:, bi, k] = f.R, f.t, f.residual, f.n_used
            dev[:, bi, k] = d
            problems += why
            if T and not f.ok.any():
                problems.append(f"{birds[bi]}_{bodies[k]}: no frame has {min_markers} or more markers (all NaN)")
    frames = mocap.frames.astype(np.float64)
    return PoseSeries(birds, bodies, frames, R, t, res, n, mocap_time=frames.copy(), problems=problems,
                      deviation=dev)


def _body_jobs(mocap, templates: dict, species, birds) -> list:
    """One (bird index, body index, (M, 3) template, mo-cap labels, problems) per body to fit.

    Raises :class:`Pop3dError` for a bird without a template or a body none of whose markers is recorded.
    """
    jobs = []
    for bi, bird in enumerate(birds):
        if bird not in templates:
            raise Pop3dError(f"no marker template (<bird>.mp) for bird {bird}")
        for k, body in enumerate(species.bodies):
            tmpl = template_markers(templates[bird], bird, body.markers)
            labels = [marker_labels(mocap.labels, bird, m) for m in body.markers]
            missing = [m for m, lab in zip(body.markers, labels) if lab is None]
            if len(missing) == len(labels):
                raise Pop3dError(f"{mocap.source or 'mo-cap data'}: no markers of {bird}_{body.prefix} "
                                 f"(looked for {bird}_{body.markers[0]} ...)")
            why = [f"{bird}_{body.prefix}: markers {missing} are not in the mo-cap data"] if missing else []
            jobs.append((bi, k, tmpl, [lab or "" for lab in labels], why))
    return jobs


def suspect_fits(poses: PoseSeries, factor: float = 5.0) -> np.ndarray:
    """(T, B, NB) bool: valid fits whose residual exceeds ``factor`` x the body's median residual.

    Marker swaps, wrong correspondences and displaced markers give residuals far
    above the noise floor (median ~0.35 mm, 99th percentile ~0.6 mm for 0.3 mm
    jitter), so 5x the median separates them from clean fits.
    """
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(poses.residual, axis=0)
    return poses.valid & (poses.residual > factor * np.maximum(med, 1e-6))


def drop_suspect(poses: PoseSeries, factor: float = 5.0) -> tuple[PoseSeries, np.ndarray]:
    """A copy with suspect fits (:func:`suspect_fits`) set to NaN, and the (T, B, NB) mask."""
    bad = suspect_fits(poses, factor)
    R, t = poses.R.copy(), poses.t.copy()
    R[bad], t[bad] = np.nan, np.nan
    return PoseSeries(list(poses.birds), list(poses.bodies), poses.frames, R, t, poses.residual,
                      poses.n_markers, poses.mocap_time, list(poses.problems), poses.deviation), bad


def smooth_poses(poses: PoseSeries, sigma_frames: float, suspect_factor: float = 5.0) -> PoseSeries:
    """Gaussian smoothing of the poses over time (normalised convolution, gaps kept).

    Translation is smoothed directly, rotation as sign-aligned quaternions
    (re-normalised); NaN poses stay NaN and do not contaminate their neighbours'
    weights. ``sigma_frames`` is the Gaussian sigma in mo-cap frames (1.0 = 10 ms at
    100 Hz); 0 returns ``poses`` unchanged. Fits whose residual exceeds
    ``suspect_factor`` x the body's median residual (swaps, displaced markers) are
    neither used for their neighbours nor smoothed themselves (QA still sees them).
    """
    from scipy.ndimage import gaussian_filter1d  # deferred: +0.5 s, only when smoothing

    if not sigma_frames:
        return poses
    valid = poses.valid
    suspect = suspect_fits(poses, suspect_factor)
    ok = valid & ~suspect
    w = gaussian_filter1d(ok.astype(np.float64), sigma_frames, axis=0, mode="constant")
    t = gaussian_filter1d(np.where(ok[..., None], poses.t, 0.0), sigma_frames, axis=0, mode="constant")
    q = matrix_to_quat(np.where(ok[..., None, None], poses.R, np.eye(3)))
    flip = np.cumsum(np.r_["0", np.zeros((1,) + ok.shape[1:]), (q[1:] * q[:-1]).sum(-1) < 0], axis=0) % 2
    q = np.where(flip[..., None] == 1, -q, q)
    qs = gaussian_filter1d(np.where(ok[..., None], q, 0.0), sigma_frames, axis=0, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        t = t / w[..., None]
    R = quat_to_matrix(qs)
    R[suspect], t[suspect] = poses.R[suspect], poses.t[suspect]
    R[~valid] = np.nan
    t[~valid] = np.nan
    return PoseSeries(list(poses.birds), list(poses.bodies), poses.frames, R, t, poses.residual,
                      poses.n_markers, poses.mocap_time, list(poses.problems), poses.deviation)


def _rows_of(frames, m):
    """Fractional row positions of fractional mo-cap frame numbers ``m`` (NaN outside)."""
    frames = np.asarray(frames, dtype=np.float64)
    if len(frames) == 0:
        return np.full(np.shape(m), np.nan)
    rows = np.interp(m, frames, np.arange(len(frames), dtype=np.float64))
    rows[~((m >= frames[0]) & (m <= frames[-1]))] = np.nan
    return rows


#: mo-cap frames per video frame assumed when nothing better is known: 100 Hz Vicon, 29.97 fps cameras
NOMINAL_RATIO = 100.0 / (30000 / 1001)
CLOCK_PPM = 50.0  #: prior uncertainty of a clock's true rate around its nominal rate, ppm


def _clock_ratio(v, m, nominal: float | None = NOMINAL_RATIO) -> float:
    """Mo-cap frames per video frame from the flashes, helped by the nominal rates.

    Each flash pair is quantised (about 1 mo-cap frame RMS: up to a video frame late
    in the video, up to a mo-cap frame in the mo-cap), so on a short sequence the
    slope of a line through a few flashes is poor (29.97 and 30 fps differ by only
    0.1%). The fitted slope is combined with ``nominal`` weighted by a 50 ppm prior,
    unless it is more than 3 standard errors away from it (then the fit is used).
    """
    if len(v) < 2:
        return float(nominal or NOMINAL_RATIO)
    b_fit = float(np.polyfit(v, m, 1)[0])
    if nominal is None:
        return b_fit
    se = np.sqrt((nominal**2 + 1.0) / 12.0) / np.sqrt(np.sum((v - v.mean()) ** 2))
    if abs(nominal - b_fit) > 3 * se + nominal * CLOCK_PPM * 1e-6:
        return b_fit
    s0 = nominal * CLOCK_PPM * 1e-6
    w_fit, w0 = 1 / se**2, 1 / s0**2
    return float((w_fit * b_fit + w0 * nominal) / (w_fit + w0))


def video_to_mocap(sync, frames, model: str = "auto", offset: float = 0.0, outside: str = "nan",
                   limit: float = np.inf, problems: list | None = None,
                   nominal_ratio: float | None = NOMINAL_RATIO) -> np.ndarray:
    """Fractional mo-cap frame numbers of video frames.

    Parameters
    ----------
    sync : pop3d.sync.SyncMap
    frames : (N,) video frame indices
    model : {"auto", "line", "piecewise"}
        ``piecewise``: linear between consecutive flashes (the reference's map).
        ``line``: one least-squares line through all flashes: the clocks drift at a
        constant rate, and each flash pair is quantised independently (up to a video
        frame, 33 ms), so the line averages that error away. ``auto`` uses the line
        unless a flash is more than 4 mo-cap frames off it (dropped video frames),
        then falls back to piecewise and says so in ``problems``.
    offset : float
        Mo-cap frames added (e.g. the offset estimated from the clicks by ``pop3d template``).
    outside, limit : as :meth:`pop3d.sync.SyncMap.video_to_mocap` (NaN outside the flashes by default).
    nominal_ratio : float or None
        Mo-cap rate / video rate expected (default 100 Hz / 29.97 fps), the prior of the line's slope.
    """
    f = np.asarray(frames, dtype=np.float64)
    m = sync.video_to_mocap(f, outside=outside, limit=limit)
    if model not in ("auto", "line", "piecewise"):
        raise Pop3dError(f"sync model must be auto, line or piecewise, got {model!r}")
    if model != "piecewise":
        v = sync.video_frames.astype(np.float64)
        mm = np.asarray(sync.mocap_frames, np.float64)
        b = _clock_ratio(v, mm, nominal_ratio)
        a = float(np.mean(mm - b * v))
        off = np.abs(a + b * v - mm).max()
        if model == "line" or off <= 4.0:
            m = np.where(np.isfinite(m), a + b * f, np.nan)
        elif problems is not None:
            problems.append(f"sync: a flash is {off:.1f} mo-cap frames off the straight line through all "
                            "flashes (dropped video frames?): using the piecewise map")
    return m + offset


#: video frames from which :func:`poses_at_video_frames` interpolates on two threads
_THREADED_FRAMES = 4096


def poses_at_video_frames(poses: PoseSeries, sync, n_frames: int | None = None,
                          outside: str = "nan", limit: float = np.inf, frames=None,
                          model: str = "piecewise", offset: float = 0.0,
                          nominal_ratio: float | None = NOMINAL_RATIO) -> PoseSeries:
    """Interpolate mo-cap poses at the mo-cap time of each video frame.

    Parameters
    ----------
    poses : PoseSeries
        Fitted poses at mo-cap frames.
    sync : pop3d.sync.SyncMap
        The camera's flash map (video frame -> fractional mo-cap frame).
    n_frames : int, optional
        F, number of video frames (default: up to the last flash).
    outside : {"nan", "linear"}
        Frames outside the first/last flash: NaN (default) or extrapolated sync.
    limit : float
        With "linear", extrapolate at most this many video frames.
    frames : (F,) int, optional
        Only these video frames (instead of 0..n_frames-1).
    model, offset, nominal_ratio : see :func:`video_to_mocap`.

    Returns
    -------
    PoseSeries with F rows; ``frames`` = video frame indices and
    ``mocap_time`` (F,) the fractional mo-cap frame (NaN = no sync).
    """
    F = int(sync.last + 1 if n_frames is None else n_frames)
    video = np.arange(F, dtype=np.float64) if frames is None else np.asarray(frames, np.float64)
    F = len(video)
    problems = list(poses.problems)
    m = video_to_mocap(sync, video, model, offset, outside, limit, problems, nominal_ratio)
    rows = _rows_of(poses.frames, m)
    B, NB = poses.t.shape[1:3]
    R, t = np.empty((F, B, NB, 3, 3)), np.empty((F, B, NB, 3))
    res, n = np.empty((F, B, NB)), np.empty((F, B, NB), np.asarray(poses.n_markers).dtype)
    halves = [slice(0, F // 2), slice(F // 2, F)] if F >= _THREADED_FRAMES else [slice(0, F)]

    def one(sl: slice) -> None:
        R[sl], t[sl], res[sl], n[sl] = _interpolated(poses, rows[sl])

    if len(halves) > 1:  # two threads: element-wise passes, each frame on its own
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(2) as pool:
            list(pool.map(one, halves))
    else:
        one(halves[0])
    return PoseSeries(list(poses.birds), list(poses.bodies), video, R, t, res, n,
                      mocap_time=m, problems=problems)


def _interpolated(poses: PoseSeries, rows):
    """R (F, B, NB, 3, 3), t (F, B, NB, 3) mm, residual (F, B, NB) mm and marker count (F, B, NB)
    at fractional pose rows ``rows`` (F,) (NaN = none): lerp of t, slerp of R between the two rows."""
    F = len(rows)
    ok = np.isfinite(rows)
    r = np.where(ok, rows, 0.0)
    i0 = np.floor(r).astype(np.int64)
    w = r - i0
    i1 = np.minimum(i0 + 1, max(len(poses.frames) - 1, 0))
    w = np.where(i1 == i0, 0.0, w)
    if len(poses.frames) == 0:
        i0 = i1 = np.zeros(F, np.int64)
    wq = w[:, None, None]
    t0, t1 = poses.t[i0], poses.t[i1]
    exact = wq == 0.0
    t = np.where(exact[..., None], t0, (1 - wq[..., None]) * t0 + wq[..., None] * t1)
    q0, q1 = matrix_to_quat(poses.R[i0]), matrix_to_quat(poses.R[i1])
    with np.errstate(invalid="ignore"):
        q = np.where(exact[..., None], q0, slerp(q0, q1, np.broadcast_to(wq, q0.shape[:-1])))
    R = quat_to_matrix(q)
    have = np.isfinite(t0[..., 0]) & (exact | np.isfinite(t1[..., 0])) & ok[:, None, None]
    R[~have] = np.nan
    t[~have] = np.nan
    res = np.where(have, np.fmax(poses.residual[i0], np.where(exact, -np.inf, poses.residual[i1])), np.nan)
    n = np.where(have, np.minimum(poses.n_markers[i0], np.where(exact, 99, poses.n_markers[i1])), 0)
    return R, t, res, n
