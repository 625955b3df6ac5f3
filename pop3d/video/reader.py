"""Frame-exact video reading with PyAV.

``VideoReader(path).read(n)`` returns the n-th frame in presentation order
(see :mod:`pop3d.video.index`), whatever the GOP structure, B-frames, start
time or timestamp gaps of the file. Reading forward continues the running
decoder (the sequential fast path); any other request seeks to the keyframe at
or before the target and decodes forward, checking every frame's timestamp.

Scaling and colour conversion happen in one ``frame.reformat`` call (swscale),
which is cheaper than a full-size RGB array followed by a resize.

A reader is not thread-safe: use one per thread (see :mod:`pop3d.video.worker`).
"""

from __future__ import annotations

from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from pop3d.errors import FormatError, Pop3dError
from pop3d.video.index import VideoIndex, load_index

__all__ = ["VideoReader", "convert_frame"]

_CONTINUE_MAX = 4  # decode forward through a keyframe rather than seek, if this close
_SEEK_RETRIES = 4


def convert_frame(frame: av.VideoFrame, size: tuple[int, int] | None = None,
                  format: str = "rgb24", interpolation: str | None = None) -> np.ndarray:
    """Scale and colour-convert a decoded frame in one swscale pass.

    Parameters
    ----------
    frame : av.VideoFrame
        A decoded frame.
    size : (W, H) int, optional
        Output size in px; None keeps the frame's own size.
    format : str
        Output pixel format: ``"rgb24"``/``"bgr24"`` give (H, W, 3) uint8,
        ``"bgra"``/``"rgba"`` (H, W, 4) uint8, ``"gray"`` (H, W) uint8.
    interpolation : str, optional
        swscale interpolation name (e.g. ``"BILINEAR"``, ``"AREA"``); None
        uses PyAV's default.

    Returns
    -------
    image : (H, W, 3|4) or (H, W) uint8
    """
    w, h = size if size is not None else (frame.width, frame.height)
    if (w, h, format) == (frame.width, frame.height, frame.format.name):
        return frame.to_ndarray()
    return frame.reformat(width=int(w), height=int(h), format=format,
                          interpolation=interpolation).to_ndarray()


class VideoReader:
    """Exact random and sequential access to the frames of one video.

    Parameters
    ----------
    path : str or Path
        Video file (its first video stream is read).
    threads : "auto" or int
        Decoder threads: ``"auto"`` uses frame threading on all cores (one
        view); 1 is right when several readers run at once (four views).
    index : VideoIndex, optional
        A prebuilt index; by default it is loaded from (or stored in) the sidecar.
    use_cache : bool
        Read/write the index sidecar.

    Attributes
    ----------
    index : VideoIndex
        Timestamps and keyframes; ``index.pts[n]`` is frame n.
    """

    def __init__(self, path: str | Path, threads: str | int = "auto",
                 index: VideoIndex | None = None, use_cache: bool = True):
        self.path = Path(path)
        self.index = index if index is not None else load_index(self.path, use_cache=use_cache)
        try:
            self._container = av.open(str(self.path))
        except (av.FFmpegError, OSError, ValueError, UnicodeDecodeError) as exc:
            raise FormatError(self.path, f"cannot open video: {exc}") from exc
        if not self._container.streams.video:
            self._container.close()
            raise FormatError(self.path, "no video stream")
        self._stream = self._container.streams.video[0]
        cc = self._stream.codec_context
        cc.thread_type = "AUTO"
        cc.thread_count = 0 if threads == "auto" else int(threads)
        self._decoder: Iterator[av.VideoFrame] | None = None
        self._next: int | None = None  # index the running decoder outputs next

    # -- properties -------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return self.index.n_frames

    def __len__(self) -> int:
        return self.index.n_frames

    @property
    def fps(self) -> Fraction:
        """Nominal frame rate in Hz (e.g. 30000/1001)."""
        return self.index.fps

    @property
    def size(self) -> tuple[int, int]:
        """Frame size (W, H) in px."""
        return self.index.size

    @property
    def position(self) -> int | None:
        """Frame index the decoder would output next without seeking (None after a seek)."""
        return self._next

    # -- decoding ---------------------------------------------------------------
    def frame(self, n: int) -> av.VideoFrame:
        """Decode and return frame ``n`` as an ``av.VideoFrame`` (display order)."""
        for _, frame in self.walk(n):  # noqa: B007 (the walk ends on frame n: the one returned)
            pass
        return frame

    def read(self, n: int, size: tuple[int, int] | None = None, format: str = "rgb24",
             interpolation: str | None = None) -> np.ndarray:
        """Return frame ``n`` as an image.

        Parameters
        ----------
        n : int
            Frame index, 0 <= n < F, display order.
        size : (W, H) int, optional
            Output size in px (None: full resolution).
        format : str
            Pixel format, see :func:`convert_frame`.

        Returns
        -------
        image : (H, W, 3) uint8 for ``rgb24``/``bgr24``
        """
        return convert_frame(self.frame(n), size, format, interpolation)

    def walk(self, n: int) -> Iterator[tuple[int, av.VideoFrame]]:
        """Decode up to frame ``n``, yielding every frame that passes on the way.

        The last item yielded is ``(n, frame_n)``. Earlier items are frames
        between the decoder's start (a keyframe or the current position) and
        ``n``; a caller may keep them (e.g. to fill a cache while stepping
        backward) or stop iterating early (the reader stays consistent).

        Yields
        ------
        index : int
            Display-order frame index.
        frame : av.VideoFrame
        """
        self._check(n)
        if not self._can_continue(n):
            self._seek(self.index.keyframe_before(n))
        retries = 0
        while True:
            idx, frame = self._next_frame(n)
            if idx > n:  # overshot (open GOP, undecodable frame): start earlier
                retries += 1
                if retries > _SEEK_RETRIES:
                    raise FormatError(self.path, f"frame {n} cannot be decoded")
                self._seek_before(n, retries)
                continue
            yield idx, frame
            if idx == n:
                return

    def frames(self, start: int = 0,
               stop: int | None = None) -> Iterator[tuple[int, av.VideoFrame]]:
        """Yield ``(n, frame)`` for n in ``start..stop-1``, decoding sequentially."""
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        if start >= stop:
            return
        for idx, frame in self.walk(start):
            if idx == start:
                yield idx, frame
        n = start + 1
        while n < stop:
            idx, frame = self._next_frame(n)
            if idx != n:  # a frame was lost: fall back to an exact read
                frame, idx = self.frame(n), n
            yield idx, frame
            n += 1

    def _check(self, n: int) -> None:
        if not 0 <= n < self.n_frames:
            raise Pop3dError(f"{self.path}: frame {n} out of range 0..{self.n_frames - 1}")

    def _can_continue(self, n: int) -> bool:
        nxt = self._next
        if nxt is None or n < nxt:
            return False
        return self.index.keyframe_before(n) <= nxt or n - nxt <= _CONTINUE_MAX

    def _seek(self, k: int) -> None:
        """Position the demuxer on keyframe ``k`` and restart the decoder."""
        self._container.seek(int(self.index.pts[k]), stream=self._stream,
                             backward=True, any_frame=False)
        self._decoder = self._container.decode(self._stream)
        self._next = None

    def _seek_before(self, n: int, retries: int) -> None:
        k = self.index.keyframe_before(n)
        for _ in range(retries):
            k = self.index.keyframe_before(max(k - 1, 0))
        self._seek(k)

    def _next_frame(self, target: int) -> tuple[int, av.VideoFrame]:
        """Next decoded frame and its display index; errors name ``target``."""
        if self._decoder is None:
            self._decoder = self._container.decode(self._stream)
        try:
            frame = next(self._decoder)
        except StopIteration:
            self._next = None
            self._decoder = None
            raise FormatError(self.path, f"decoder ended before frame {target}") from None
        except av.FFmpegError as exc:
            self._next = None
            self._decoder = None
            raise FormatError(self.path, f"decoding frame {target} failed: {exc}") from exc
        pts = frame.pts if frame.pts is not None else frame.best_effort_timestamp
        idx = self.index.index_of_pts(pts) if pts is not None else -1
        if idx < 0:
            self._next = None
            raise FormatError(self.path, f"decoded a frame with timestamp {pts} that is not in "
                              "the index (stale index? rebuild with `pop3d video-index --rebuild`)")
        self._next = idx + 1
        return idx, frame

    # -- lifetime ---------------------------------------------------------------
    def close(self) -> None:
        """Close the container (call from the thread that decodes)."""
        self._decoder = None
        self._container.close()

    def __enter__(self) -> "VideoReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
