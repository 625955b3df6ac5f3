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

__all__ = ["MarkerBlobs", "find_marker_blobs", "static_background", "pose_from_blobs", "lag_from_blobs"]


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


def _half_max_centroid(win: np.ndarray) -> tuple[float, float, float]:
    """Centroid (x, y) px of the pixels above half the peak of ``win`` (background removed), and the peak."""
    peak = float(win.max())
    w = np.clip(win - 0.5 * peak, 0, None)
    s = w.sum()
    yy, xx = np.mgrid[:win.shape[0], :win.shape[1]]
    return float((w * xx).sum() / s), float((w * yy).sum() / s), peak


def static_background(video, n: int = 48) -> np.ndarray:
    """(H, W) float32 grey per-pixel median of ``n`` frames spread over the video: what never moves."""
    import av

    try:
        container = av.open(str(video))
    except (av.error.FFmpegError, OSError) as exc:
        raise Pop3dError(f"{video}: cannot open video ({exc})") from None
    with container:
        stream = container.streams.video[0]
        total = stream.frames or 0
        step = max(1, total // n) if total else 5
        frames = [f.to_ndarray(format="gray") for k, f in enumerate(container.decode(stream)) if k % step == 0]
    if not frames:
        raise Pop3dError(f"{video}: no frames")
    return np.median(np.stack(frames[:n]), axis=0).astype(np.float32)


def _visible_apart(uv: np.ndarray, size, r: int, apart_px: float) -> np.ndarray:
    """(M,) bool: projection inside the image by ``r + 3`` px and no other marker within ``apart_px``."""
    w, h = size
    ok = np.isfinite(uv).all(1) & (uv[:, 0] >= r + 3) & (uv[:, 0] < w - r - 4) \
        & (uv[:, 1] >= r + 3) & (uv[:, 1] < h - r - 4)
    d = np.linalg.norm(uv[:, None] - uv[None], axis=-1) + np.eye(len(uv)) * 1e9
    return ok & (np.nanmin(np.where(np.isfinite(d), d, 1e9), axis=1) > apart_px)


def find_marker_blobs(video, cam, mocap, columns, video_to_mocap, step: int = 1, search_px: float = 3.0,
                      contrast: float = 12.0, apart_px: float = 5.0) -> MarkerBlobs:
    """Bright blobs at the projections of mo-cap markers ``columns`` in every ``step``-th frame.

    The static background (per-pixel median over the video) is subtracted, so a
    marker stands out against the bird as against the wall; its centre is the
    centroid of the pixels above half its peak (the whole ball, not its highlight).

    Parameters
    ----------
    cam : Camera with a first pose.
    mocap : MocapData; columns : (M,) int its bird-marker columns.
    video_to_mocap : callable (N,) video frames -> (N,) mo-cap frames (the first sync).
    search_px : float, how far from its projection a marker is looked for.
    contrast : float, grey levels the peak must stand above the background.
    apart_px : float, markers whose projections lie closer than this are skipped.
    """
    import av

    r = int(np.ceil(search_px))
    bg = static_background(video)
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
            ok = _visible_apart(uv, cam.size, r, apart_px)
            if not ok.any():
                continue
            diff = frame.to_ndarray(format="gray").astype(np.float32) - bg
            for j in np.flatnonzero(ok):
                cx, cy = int(round(uv[j, 0])), int(round(uv[j, 1]))
                inner = diff[cy - r:cy + r + 1, cx - r:cx + r + 1]
                iy, ix = np.unravel_index(int(np.argmax(inner)), inner.shape)
                py, px_ = cy - r + iy, cx - r + ix
                win = diff[py - 2:py + 3, px_ - 2:px_ + 3]
                if win.shape != (5, 5) or inner[iy, ix] < contrast:
                    continue
                dx, dy, _ = _half_max_centroid(win)
                frames.append(k)
                cols.append(columns[j])
                pxs.append((px_ - 2 + dx, py - 2 + dy))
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
