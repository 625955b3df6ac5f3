"""Mo-cap markers found in the video as bright blobs near their projections.

With a first pose (from the clicks) and a first sync (from the flashes), every
tracked marker of every bird is projected into every ``step``-th video frame;
the brightest pixel within ``search_px`` of the projection, if it stands out
from its surroundings, is refined to a sub-pixel centroid. Markers whose
projections lie closer than ``2 * search_px`` to another marker's are skipped
(the blob could be either). The observations then refine the pose
(all markers, the whole recording) and the time offset (the lag at which the
markers reproject best).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calib.synccheck import interpolate_points
from ..errors import Pop3dError

__all__ = ["MarkerBlobs", "find_marker_blobs", "pose_from_blobs", "lag_from_blobs"]


@dataclass
class MarkerBlobs:
    """Observations of mo-cap markers in one video: frames (N,), mo-cap columns (N,), px (N, 2)."""

    frames: np.ndarray
    columns: np.ndarray
    px: np.ndarray

    def points3d(self, mocap, video_to_mocap) -> np.ndarray:
        """(N, 3) world mm of each observed marker at its frame through ``video_to_mocap``."""
        out = np.full((self.frames.size, 3), np.nan)
        mf = video_to_mocap(self.frames.astype(np.float64))
        for col in np.unique(self.columns):
            sel = self.columns == col
            out[sel] = interpolate_points(mocap.points[:, [col]], mocap.first_frame, mf[sel])[:, 0]
        return out


def _centroid(win: np.ndarray, background: float) -> tuple[float, float]:
    w = np.clip(win - background, 0, None)
    s = w.sum()
    if s <= 0:
        return 0.0, 0.0
    yy, xx = np.mgrid[:win.shape[0], :win.shape[1]]
    return float((w * xx).sum() / s), float((w * yy).sum() / s)


def find_marker_blobs(video, cam, mocap, columns, video_to_mocap, step: int = 2, search_px: float = 3.0,
                      contrast: float = 35.0) -> MarkerBlobs:
    """Bright blobs at the projections of mo-cap markers ``columns`` in every ``step``-th frame.

    Parameters
    ----------
    cam : Camera with a first pose.
    mocap : MocapData; columns : (M,) int its bird-marker columns.
    video_to_mocap : callable (N,) video frames -> (N,) mo-cap frames (the first sync).
    contrast : float, grey levels the peak must stand above the window's median.
    """
    import av

    r = int(np.ceil(search_px))
    w, h = cam.size
    frames, cols, pxs = [], [], []
    try:
        container = av.open(str(video))
    except (av.error.FFmpegError, OSError) as exc:
        raise Pop3dError(f"{video}: cannot open video ({exc})") from None
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for k, frame in enumerate(container.decode(stream)):
            if k % step:
                continue
            X = interpolate_points(mocap.points[:, columns], mocap.first_frame, video_to_mocap(np.array([k], float)))[0]
            uv = cam.project(X)
            ok = np.isfinite(uv).all(1) & (uv[:, 0] >= r + 2) & (uv[:, 0] < w - r - 3) \
                & (uv[:, 1] >= r + 2) & (uv[:, 1] < h - r - 3)
            if not ok.any():
                continue
            d = np.linalg.norm(uv[:, None] - uv[None], axis=-1) + np.eye(len(uv)) * 1e9
            ok &= np.nanmin(np.where(np.isfinite(d), d, 1e9), axis=1) > 2 * search_px + 2
            img = frame.to_ndarray(format="gray").astype(np.float32)
            for j in np.flatnonzero(ok):
                cx, cy = int(round(uv[j, 0])), int(round(uv[j, 1]))
                win = img[cy - r - 2:cy + r + 3, cx - r - 2:cx + r + 3]
                inner = win[2:-2, 2:-2]
                iy, ix = np.unravel_index(int(np.argmax(inner)), inner.shape)
                bg = float(np.median(win))
                if inner[iy, ix] - bg < contrast:
                    continue
                y0, x0 = iy + 2 - 1, ix + 2 - 1
                dx, dy = _centroid(win[y0:y0 + 3, x0:x0 + 3], bg)
                frames.append(k)
                cols.append(columns[j])
                pxs.append((cx - r - 2 + x0 + dx, cy - r - 2 + y0 + dy))
    return MarkerBlobs(np.array(frames, dtype=np.int64), np.array(cols, dtype=np.int64),
                       np.array(pxs, dtype=np.float64).reshape(-1, 2))


def pose_from_blobs(cam, blobs: MarkerBlobs, mocap, video_to_mocap, ransac_px: float = 2.0):
    """Refit ``cam``'s pose on every blob (PnP + RANSAC + LM); returns (ExtrinsicsResult, (px, X))."""
    from ..calib import extrinsics

    X = blobs.points3d(mocap, video_to_mocap)
    ok = np.isfinite(X).all(1)
    res = extrinsics.solve_extrinsics(X[ok], blobs.px[ok], cam.K, cam.dist, cam.size, ransac_px)
    return res, (blobs.px[ok][res.inliers], X[ok][res.inliers])


def lag_from_blobs(cam, blobs: MarkerBlobs, mocap, sync_a: float, sync_b: float, lags_ms) -> tuple[float, np.ndarray]:
    """Lag (ms, + = mo-cap later) at which the blobs reproject best; also the median error per lag (px)."""
    rate = mocap.rate
    errs = []
    for lag in lags_ms:
        X = blobs.points3d(mocap, lambda f, lag=lag: sync_a + sync_b * f + lag * rate / 1e3)
        e = np.linalg.norm(cam.project(X) - blobs.px, axis=1)
        e = e[np.isfinite(e)]
        errs.append(np.mean(np.minimum(e, 3.0) ** 2) if e.size else np.inf)  # robust: errors capped at 3 px
    errs = np.asarray(errs)
    return float(lags_ms[int(np.argmin(errs))]), errs
