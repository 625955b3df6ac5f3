"""Camera pose from 2D-3D correspondences (the paper's subject-based method).

The user clicks a tracked marker (e.g. a backpack marker) in up to ~30 video
frames of one camera; its 3D position at those frames comes from the mo-cap
through the sync map (interpolated at the fractional mo-cap frame). With the
intrinsics known, ``cv2.solvePnPRansac`` (EPnP inside RANSAC) finds the pose
and Levenberg-Marquardt refines it on the inliers. Correspondences can also
come from a CSV with columns ``u_px,v_px,x_mm,y_mm,z_mm`` (optional ``frame``,
``label``).

:func:`refine_cameras` adjusts the extrinsics of all cameras together from
points seen in several views (e.g. annotated keypoints, with free 3D
positions) plus anchor points whose 3D position is known (mo-cap markers),
using ``scipy.optimize.least_squares``. The anchors fix the world frame.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pop3d.camera import Camera
from pop3d.errors import FormatError, Pop3dError

__all__ = ["ExtrinsicsResult", "solve_extrinsics", "read_correspondences_csv", "write_correspondences_csv",
           "points_from_mocap", "volume_coverage", "image_coverage", "refine_cameras", "CameraObservations",
           "refine_poses_and_offsets"]

MIN_POINTS = 6


@dataclass
class ExtrinsicsResult:
    """A camera pose and how well it is supported.

    Attributes
    ----------
    rvec, tvec : (3,) float64 world -> camera (rad, mm).
    inliers : (N,) bool, correspondences kept by RANSAC.
    errors_px : (N,) float64 reprojection error of every correspondence, px.
    rms_px : float, RMS over the inliers, px.
    image_coverage : float, convex hull of the inlier clicks / image area.
    volume_coverage : float, convex hull of the inlier 3D points / hull of the
        tracking volume (NaN if no volume was given).
    """

    rvec: np.ndarray
    tvec: np.ndarray
    inliers: np.ndarray
    errors_px: np.ndarray
    rms_px: float
    image_coverage: float
    volume_coverage: float = float("nan")

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre, world mm."""
        return -cv2.Rodrigues(self.rvec)[0].T @ self.tvec

    def camera(self, base: Camera) -> Camera:
        """``base`` (intrinsics) with this pose."""
        return base.with_pose(self.rvec, self.tvec)

    def summary(self) -> dict:
        """JSON-ready summary."""
        return {"rvec": self.rvec.tolist(), "tvec": self.tvec.tolist(), "center_mm": self.center.tolist(),
                "rms_px": self.rms_px, "n_points": int(self.inliers.size), "n_inliers": int(self.inliers.sum()),
                "max_error_px": float(np.nanmax(self.errors_px)), "image_coverage": self.image_coverage,
                "volume_coverage": self.volume_coverage}


def image_coverage(points_px, size) -> float:
    """Convex hull area of (N, 2) px points over the image area (0 for < 3 points)."""
    p = np.asarray(points_px, dtype=np.float32).reshape(-1, 2)
    if len(p) < 3:
        return 0.0
    return float(cv2.contourArea(cv2.convexHull(p)) / (size[0] * size[1]))


def volume_coverage(points3d, volume_points) -> float:
    """Hull volume of (N, 3) sample points over the hull of (T, 3) tracked positions (mm, NaN ignored)."""
    from scipy.spatial import ConvexHull, QhullError

    p = np.asarray(points3d, float).reshape(-1, 3)
    v = np.asarray(volume_points, float).reshape(-1, 3)
    p, v = p[np.isfinite(p).all(1)], v[np.isfinite(v).all(1)]
    try:
        return float(min(ConvexHull(p).volume / ConvexHull(v).volume, 1.0))
    except (QhullError, ValueError, ZeroDivisionError):
        return 0.0


def solve_extrinsics(points3d, points2d, K, dist, size, ransac_px: float = 8.0,
                     volume=None) -> ExtrinsicsResult:
    """Camera pose from 2D-3D correspondences.

    Parameters
    ----------
    points3d : (N, 3) float64 world mm.
    points2d : (N, 2) float64 px (distorted, as clicked).
    K : (3, 3) float64; dist : (n,) float64 (OpenCV order).
    size : (W, H) px.
    ransac_px : float
        RANSAC inlier threshold, px.
    volume : (T, 3) float64, optional
        Tracked positions spanning the volume of interest (for the coverage figure).

    Returns
    -------
    ExtrinsicsResult

    Raises
    ------
    Pop3dError
        Fewer than 6 finite correspondences, or no pose found.
    """
    X = np.asarray(points3d, dtype=np.float64).reshape(-1, 3)
    x = np.asarray(points2d, dtype=np.float64).reshape(-1, 2)
    if len(X) != len(x):
        raise Pop3dError(f"{len(X)} 3D points but {len(x)} clicks")
    ok = np.isfinite(X).all(1) & np.isfinite(x).all(1)
    if ok.sum() < MIN_POINTS:
        raise Pop3dError(f"need at least {MIN_POINTS} clicks with a known 3D position, got {int(ok.sum())}")
    found, rvec, tvec, idx = cv2.solvePnPRansac(X[ok], x[ok], K, dist, reprojectionError=ransac_px,
                                                iterationsCount=500, confidence=0.999, flags=cv2.SOLVEPNP_EPNP)
    if not found or idx is None or len(idx) < MIN_POINTS:
        raise Pop3dError(f"no camera pose fits the clicks (RANSAC at {ransac_px} px found "
                         f"{0 if idx is None else len(idx)} inliers); check the marker and the frames")
    inl = np.zeros(len(X), bool)
    inl[np.flatnonzero(ok)[idx.ravel()]] = True
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rvec, tvec = cv2.solvePnPRefineLM(X[inl], x[inl], K, dist, rvec, tvec, criteria=crit)
    proj, _ = cv2.projectPoints(np.where(ok[:, None], X, 0), rvec, tvec, K, dist)
    err = np.where(ok, np.linalg.norm(proj.reshape(-1, 2) - x, axis=1), np.nan)
    inl &= err < ransac_px
    return ExtrinsicsResult(rvec.ravel(), tvec.ravel(), inl, err, float(np.sqrt(np.mean(err[inl] ** 2))),
                            image_coverage(x[inl], size),
                            volume_coverage(X[inl], volume) if volume is not None else float("nan"))


def points_from_mocap(mocap, label: str, sync, video_frames) -> np.ndarray:
    """3D positions of one marker at video frames, via the sync map.

    Parameters
    ----------
    mocap : MocapData
    label : str, marker label as in the file.
    sync : SyncMap
    video_frames : (N,) int video frames of the clicks.

    Returns
    -------
    (N, 3) float64 world mm, linearly interpolated at the fractional mo-cap
    frame; NaN outside the sync range or where the marker is missing.
    """
    from .synccheck import interpolate_points

    col = mocap.points[:, [mocap.index(label)]]
    return interpolate_points(col, mocap.first_frame, sync.video_to_mocap(video_frames))[:, 0]


_ALIASES = {"u": "u_px", "v": "v_px", "x": "x_mm", "y": "y_mm", "z": "z_mm"}


def read_correspondences_csv(path):
    """Read 2D-3D correspondences.

    The CSV has a header with ``u_px, v_px, x_mm, y_mm, z_mm`` (or ``u, v, x,
    y, z``) and optionally ``frame`` and ``label``.

    Returns
    -------
    points2d : (N, 2) float64 px
    points3d : (N, 3) float64 mm
    frames : (N,) int64 or None
    """
    path = Path(path)
    try:
        rows = list(csv.DictReader(path.open(newline="")))
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    if not rows:
        raise FormatError(path, "no rows")
    cols = {(_ALIASES.get(k.strip().lower(), k.strip().lower())): k for k in rows[0]}
    need = ["u_px", "v_px", "x_mm", "y_mm", "z_mm"]
    missing = [c for c in need if c not in cols]
    if missing:
        raise FormatError(path, f"missing column(s) {', '.join(missing)} (header: u_px,v_px,x_mm,y_mm,z_mm)", line=1)
    vals = np.full((len(rows), 5), np.nan)
    for i, r in enumerate(rows):
        for j, c in enumerate(need):
            cell = (r[cols[c]] or "").strip()
            try:
                vals[i, j] = float(cell) if cell else np.nan
            except ValueError:
                raise FormatError(path, f"not a number: {cell!r}", line=i + 2, column=cols[c]) from None
    frames = np.array([int(r[cols["frame"]]) for r in rows]) if "frame" in cols else None
    return vals[:, :2], vals[:, 2:], frames


def write_correspondences_csv(path, points2d, points3d, frames=None) -> Path:
    """Write correspondences in the layout :func:`read_correspondences_csv` reads."""
    from pop3d.atomic import atomic_write

    with atomic_write(path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow((["frame"] if frames is not None else []) + ["u_px", "v_px", "x_mm", "y_mm", "z_mm"])
        for i, (p, X) in enumerate(zip(points2d, points3d)):
            w.writerow(([int(frames[i])] if frames is not None else []) + [repr(float(v)) for v in (*p, *X)])
    return Path(path)


def _jac_sparsity(cam_of_obs, point_of_obs, point_offset: int, n_par: int):
    """Sparsity of the (2 N_obs, n_par) Jacobian: each observation's 2 residuals
    depend on its camera's 6 pose parameters and its point's 3 coordinates
    (-1 = held fixed)."""
    from scipy.sparse import coo_matrix

    rows = np.arange(2 * cam_of_obs.size).reshape(-1, 2)
    has_cam, has_pt = cam_of_obs >= 0, point_of_obs >= 0
    r_cam = np.repeat(rows[has_cam], 6, axis=1).ravel()
    c_cam = np.tile(6 * cam_of_obs[has_cam][:, None] + np.arange(6), (1, 2)).ravel()
    r_pt = np.repeat(rows[has_pt], 3, axis=1).ravel()
    c_pt = np.tile(point_offset + 3 * point_of_obs[has_pt][:, None] + np.arange(3), (1, 2)).ravel()
    return coo_matrix((np.ones(r_cam.size + r_pt.size, dtype=np.int8),
                       (np.concatenate([r_cam, r_pt]), np.concatenate([c_cam, c_pt]))),
                      shape=(2 * cam_of_obs.size, n_par)).tocsr()


def refine_cameras(cameras, points2d, points3d, fixed=None, loss: str = "huber", f_scale: float = 2.0):
    """Adjust all cameras' extrinsics (and the free 3D points) to the 2D observations.

    Parameters
    ----------
    cameras : list of C Camera (intrinsics kept).
    points2d : (C, N, 2) float64 px, NaN where a point is not seen in a camera.
    points3d : (N, 3) float64 world mm, initial positions (e.g. triangulated).
    fixed : (N,) bool, optional
        Points whose 3D position is known (mo-cap markers); at least 3 are
        needed to hold the world frame, otherwise camera 1 is held fixed.
    loss, f_scale : robust loss of ``least_squares`` (f_scale in px).

    Returns
    -------
    cameras : list of Camera with refined poses
    points3d : (N, 3) float64 refined positions
    rms_px : (C,) float64 reprojection RMS per camera after refinement
    """
    from scipy.optimize import least_squares

    obs = np.asarray(points2d, float)
    X0 = np.asarray(points3d, float).copy()
    C, N = obs.shape[:2]
    fixed = np.zeros(N, bool) if fixed is None else np.asarray(fixed, bool)
    hold_first = fixed.sum() < 3
    free = np.flatnonzero(~fixed & np.isfinite(X0).all(1))
    cam_ids = np.arange(1 if hold_first else 0, C)
    seen = np.isfinite(obs).all(-1) & np.isfinite(X0).all(1)[None, :]
    ci, pi = np.nonzero(seen)
    free_pos = np.full(N, -1)
    free_pos[free] = np.arange(free.size)
    cam_pos = np.full(C, -1)
    cam_pos[cam_ids] = np.arange(cam_ids.size)

    def unpack(theta):
        poses = theta[:6 * cam_ids.size].reshape(-1, 6)
        X = X0.copy()
        X[free] = theta[6 * cam_ids.size:].reshape(-1, 3)
        return poses, X

    def residuals(theta):
        poses, X = unpack(theta)
        res = np.empty((ci.size, 2))
        for c in range(C):
            m = ci == c
            r, t = (poses[cam_pos[c], :3], poses[cam_pos[c], 3:]) if cam_pos[c] >= 0 else (cameras[c].rvec, cameras[c].tvec)
            res[m] = cameras[c].with_pose(r, t).project(X[pi[m]]) - obs[c, pi[m]]
        return res.ravel()

    n_par = 6 * cam_ids.size + 3 * free.size
    sparsity = _jac_sparsity(cam_pos[ci], free_pos[pi], 6 * cam_ids.size, n_par)
    theta0 = np.concatenate([np.concatenate([cameras[c].rvec, cameras[c].tvec]) for c in cam_ids] + [X0[free].ravel()])
    sol = least_squares(residuals, theta0, jac_sparsity=sparsity, loss=loss, f_scale=f_scale, x_scale="jac",
                        method="trf", ftol=1e-10, xtol=1e-10)
    poses, X = unpack(sol.x)
    out = [cameras[c].with_pose(poses[cam_pos[c], :3], poses[cam_pos[c], 3:]) if cam_pos[c] >= 0 else cameras[c]
           for c in range(C)]
    res = residuals(sol.x).reshape(-1, 2)
    rms = np.array([np.sqrt(np.mean(np.sum(res[ci == c] ** 2, 1))) if np.any(ci == c) else np.nan for c in range(C)])
    return out, X, rms


@dataclass
class CameraObservations:
    """Mo-cap markers seen by one camera: at mo-cap frames ``mocap_frames`` (N,) (through the camera's
    sync, at lag 0), marker columns ``columns`` (N,) of the mo-cap array, seen at ``px`` (N, 2);
    ``groups`` (N,) int, optional: observations of a group share one precision, estimated from their
    residuals, and each weighs by it (clicks, markers found by their balls' size in the image)."""

    mocap_frames: np.ndarray
    columns: np.ndarray
    px: np.ndarray
    groups: np.ndarray | None = None


def _marker_at(points, first_frame: int, columns, frames) -> np.ndarray:
    """(N, 3) position of marker ``columns[i]`` at fractional mo-cap frame ``frames[i]`` (linear; NaN outside)."""
    f = np.asarray(frames, float) - first_frame
    t = points.shape[0]
    ok = np.isfinite(f) & (f >= 0) & (f <= t - 1)
    i0 = np.clip(np.floor(np.where(ok, f, 0)).astype(int), 0, max(t - 2, 0))
    w = (np.where(ok, f, 0) - i0)[:, None]
    out = points[i0, columns] * (1 - w) + points[np.minimum(i0 + 1, t - 1), columns] * w
    out[~ok] = np.nan
    return out


def refine_poses_and_offsets(cameras, observations, points, first_frame: int, rate: float, lag_bounds_ms,
                             f_scale: float = 1.0, drift_bounds_ppm=None):
    """Bundle adjustment of every camera's pose and time offset on mo-cap markers (world fixed).

    The world is the mo-cap's and every camera has its own clock, so nothing is shared: each
    camera is solved on its own (:func:`pop3d.calib.posetime.fit_pose_time`).

    Parameters
    ----------
    cameras : list of C Camera (intrinsics kept, first poses).
    observations : list of C CameraObservations.
    points : (T, M, 3) float64 mo-cap trajectories, world mm, NaN = missing.
    first_frame : int, mo-cap frame number of ``points[0]``; rate : float, mo-cap Hz.
    lag_bounds_ms : list of C (lo, hi) ms, where each camera's time offset may move
        (+ = mo-cap later), e.g. the window its flashes allow.
    f_scale : float, px, scale of the robust (Cauchy) loss: a swapped or mismatched marker counts little.
    drift_bounds_ppm : list of C (lo, hi) ppm, optional
        Also fit a clock drift per camera within these bounds: an observation at mo-cap
        frame ``m`` moves by ``lag + drift * 1e-6 * (m - m_ref)`` (``m_ref`` the
        camera's mean observed frame, so the lag is the offset at mid-recording).

    Returns
    -------
    cameras : list of C Camera with refined poses
    lags_ms : (C,) float64 time offset of each camera (at its mean observed frame with a drift)
    errors_px : list of C (N,) reprojection errors after refinement
    drifts : (C,) float64 ppm, (C,) their 1-sigma, ppm, and (C,) the 1-sigma of each camera centre, mm
        (only with ``drift_bounds_ppm``; see :class:`pop3d.calib.posetime.PoseTimeFit`)
    """
    from .posetime import fit_pose_time

    fits = [fit_pose_time(cam, o, points, first_frame, rate, lag_bounds_ms[c],
                          None if drift_bounds_ppm is None else drift_bounds_ppm[c], f_scale)
            for c, (cam, o) in enumerate(zip(cameras, observations))]
    out, lags, errs = [f.camera for f in fits], np.array([f.lag_ms for f in fits]), [f.errors_px for f in fits]
    if drift_bounds_ppm is None:
        return out, lags, errs
    return out, lags, errs, tuple(np.array([getattr(f, k) for f in fits])
                                  for k in ("drift_ppm", "drift_sd_ppm", "centre_sd_mm"))


def _centre_jacobian(theta: np.ndarray) -> np.ndarray:
    """(3, 6) derivative of the camera centre ``-R(rvec)^T tvec`` (mm) by (rvec, tvec), numerically."""
    def centre(p):
        return -cv2.Rodrigues(p[:3])[0].T @ p[3:6]

    J = np.empty((3, 6))
    for i, h in enumerate([1e-7] * 3 + [1e-4] * 3):
        d = np.zeros(6)
        d[i] = h
        J[:, i] = (centre(theta[:6] + d) - centre(theta[:6] - d)) / (2 * h)
    return J
