"""The map between video frames and mo-cap frames, from LED flashes seen by both.

Flash ``k`` is seen at video frame ``video_frames[k]`` (0-based index in that
camera's mp4) and at mo-cap frame ``mocap_frames[k]`` (the mo-cap file's own frame
number). Between flashes the map is linear, as in the reference pipeline; unlike
it, :meth:`SyncMap.video_to_mocap` returns fractional mo-cap frames so that poses
can be interpolated at the true video time instead of rounded to 10 ms.

Outside the first and last flash there is no measurement. The default is NaN (no
sync, said explicitly); ``outside="linear"`` extrapolates with the nearest
segment's rate, up to ``limit`` video frames beyond the end flashes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SyncMap"]


@dataclass(frozen=True)
class SyncMap:
    """Piecewise-linear video -> mo-cap frame map.

    Attributes
    ----------
    video_frames : (K,) int64
        Video frame index of each flash, strictly increasing.
    mocap_frames : (K,) int64 or float64
        Mo-cap frame number of the same flash, strictly increasing.
    """

    video_frames: np.ndarray
    mocap_frames: np.ndarray

    def __post_init__(self):
        v = np.asarray(self.video_frames).ravel()
        m = np.asarray(self.mocap_frames).ravel()
        if v.size != m.size:
            raise ValueError(f"sync arrays differ in length: {v.size} video vs {m.size} mo-cap flashes")
        if v.size < 2:
            raise ValueError(f"a sync map needs at least 2 flashes, got {v.size}")
        if np.any(np.diff(v) <= 0) or np.any(np.diff(m) <= 0):
            raise ValueError("sync flash frames must be strictly increasing")
        object.__setattr__(self, "video_frames", v)
        object.__setattr__(self, "mocap_frames", m)

    @property
    def first(self) -> int:
        """Video frame of the first flash."""
        return int(self.video_frames[0])

    @property
    def last(self) -> int:
        """Video frame of the last flash."""
        return int(self.video_frames[-1])

    def rate_ratio(self) -> float:
        """Mean mo-cap frames per video frame (about 100/30)."""
        v, m = self.video_frames, self.mocap_frames
        return float((m[-1] - m[0]) / (v[-1] - v[0]))

    def in_range(self, frames) -> np.ndarray:
        """(N,) bool: frames between the first and last flash (inclusive)."""
        f = np.asarray(frames, dtype=np.float64)
        return (f >= self.video_frames[0]) & (f <= self.video_frames[-1])

    def video_to_mocap(self, frames, outside: str = "nan", limit: float = np.inf) -> np.ndarray:
        """Fractional mo-cap frame numbers of video frames.

        Parameters
        ----------
        frames : (N,) int or float, video frame indices.
        outside : {"nan", "linear"}
            What to return before the first / after the last flash.
        limit : float
            With "linear", extrapolate at most this many video frames; NaN beyond.

        Returns
        -------
        (N,) float64 mo-cap frame numbers (NaN where there is no sync).
        """
        f = np.asarray(frames, dtype=np.float64)
        v = self.video_frames.astype(np.float64)
        m = self.mocap_frames.astype(np.float64)
        out = np.interp(f, v, m)
        lo, hi = f < v[0], f > v[-1]
        if outside == "nan":
            out[lo | hi] = np.nan
        elif outside == "linear":
            r0 = (m[1] - m[0]) / (v[1] - v[0])
            r1 = (m[-1] - m[-2]) / (v[-1] - v[-2])
            out = np.where(lo, m[0] + (f - v[0]) * r0, out)
            out = np.where(hi, m[-1] + (f - v[-1]) * r1, out)
            out[(lo & (v[0] - f > limit)) | (hi & (f - v[-1] > limit))] = np.nan
        else:
            raise ValueError(f"outside must be 'nan' or 'linear', got {outside!r}")
        return out

    def mocap_to_video(self, mocap_frames) -> np.ndarray:
        """Inverse map (fractional video frames; NaN outside the flashes)."""
        m = np.asarray(mocap_frames, dtype=np.float64)
        v = self.video_frames.astype(np.float64)
        mm = self.mocap_frames.astype(np.float64)
        out = np.interp(m, mm, v)
        out[(m < mm[0]) | (m > mm[-1])] = np.nan
        return out

    def to_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The published pickle payload: (video frames int64, mo-cap frames int64)."""
        return (self.video_frames.astype(np.int64), np.rint(self.mocap_frames).astype(np.int64))
