"""The one current frame of an open sequence.

Every view (video views, 3D panel, timeline, frame spin box, slider) reads the
frame from a :class:`Playhead` and writes it back through ``playhead.frame =
i``; they redraw on :attr:`Playhead.frame_changed`. The setter clamps and
ignores equal values, so views that echo the value back cause no loops and no
signal blocking is needed anywhere.

GUI-free: psygnal only, no Qt. Playback timers live in the app and call
:meth:`Playhead.step`.
"""

from __future__ import annotations

import numpy as np
from psygnal import Signal

__all__ = ["Playhead"]


class Playhead:
    """Current video frame index (0-based, display order) of a sequence.

    Parameters
    ----------
    n_frames : int
        Number of video frames F (>= 1). Valid frames are 0 .. F-1.
    frame : int, optional
        Initial frame (clamped), default 0.

    Notes
    -----
    ``frame_changed(int)`` is emitted only when the frame really changes.
    ``loop_changed(int, int)`` is emitted when the loop range changes.
    """

    frame_changed = Signal(int)
    loop_changed = Signal(int, int)

    def __init__(self, n_frames: int, frame: int = 0) -> None:
        n_frames = int(n_frames)
        if n_frames < 1:
            raise ValueError(f"Playhead needs at least one frame, got n_frames={n_frames}")
        self._n_frames = n_frames
        self._frame = self.clamp(frame)
        self._loop = (0, n_frames - 1)

    # ------------------------------------------------------------------ frame
    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return self._n_frames

    @property
    def frame(self) -> int:
        """The current frame, 0 <= frame < F."""
        return self._frame

    @frame.setter
    def frame(self, value) -> None:
        value = self.clamp(value)
        if value != self._frame:
            self._frame = value
            self.frame_changed.emit(value)

    def seek(self, frame) -> int:
        """Go to ``frame`` (clamped) and return the frame now current."""
        self.frame = frame
        return self._frame

    def step(self, delta: int = 1, loop: bool = False) -> int:
        """Move by ``delta`` frames and return the new frame.

        Parameters
        ----------
        delta : int
            Frames to move (negative moves back).
        loop : bool
            If True, wrap around inside the loop range instead of clamping.
        """
        target = self._frame + int(delta)
        if loop:
            start, stop = self._loop
            if target > stop or target < start:
                span = stop - start + 1
                target = start + (target - start) % span
        self.frame = target
        return self._frame

    def clamp(self, value) -> int:
        """Return ``value`` rounded to an int and clamped to 0 .. F-1.

        Raises
        ------
        ValueError
            If ``value`` is NaN or infinite.
        """
        v = float(value)
        if not np.isfinite(v):
            raise ValueError(f"frame must be a finite number, got {value!r}")
        return int(min(max(int(round(v)), 0), self._n_frames - 1))

    # ------------------------------------------------------------------- loop
    @property
    def loop_range(self) -> tuple[int, int]:
        """(first, last) frame of the playback loop, inclusive."""
        return self._loop

    @loop_range.setter
    def loop_range(self, value: tuple[int, int]) -> None:
        start, stop = sorted((self.clamp(value[0]), self.clamp(value[1])))
        if (start, stop) != self._loop:
            self._loop = (start, stop)
            self.loop_changed.emit(start, stop)

    def next_in(self, frames: np.ndarray, direction: int = 1) -> int | None:
        """The first frame of ``frames`` strictly after (or before) the current one.

        Parameters
        ----------
        frames : (N,) int array
            Sorted candidate frames (e.g. flagged frames).
        direction : int
            +1 for the next frame, -1 for the previous one.

        Returns
        -------
        int or None
            The frame, or None when there is none in that direction.
        """
        frames = np.asarray(frames, dtype=np.int64)
        if direction >= 0:
            i = np.searchsorted(frames, self._frame, side="right")
            return int(frames[i]) if i < frames.size else None
        i = np.searchsorted(frames, self._frame, side="left") - 1
        return int(frames[i]) if i >= 0 else None
