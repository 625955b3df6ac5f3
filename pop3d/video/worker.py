"""One decode thread per camera: newest request wins, cache, direction-aware read-ahead.

A :class:`DecodeWorker` owns a :class:`~pop3d.video.reader.VideoReader` (and
so the PyAV container) inside its own thread; the container is opened and
closed there. Other threads only talk to it through :meth:`DecodeWorker.request`
and friends, which never block on decoding:

* a request for a cached frame returns the image at once;
* otherwise the newest request replaces any pending one (a burst of requests
  while scrubbing decodes only the last) and the image is delivered later via
  ``on_frame(camera, index, image)``, **called in the worker thread** (a Qt
  app must forward it to the GUI thread with a queued signal);
* when idle, the worker fills the cache around the cursor: ``read_ahead``
  frames in the last stepping direction first, then ``read_behind`` the other
  way. Every frame that passes through the decoder inside that window is kept,
  so stepping backward costs one keyframe seek per GOP, not one per step.

Frames are converted to the view size in the decoder's reformat call; full
resolution is decoded only on demand (:meth:`DecodeWorker.request_full`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pop3d.video.cache import FrameCache
from pop3d.video.index import VideoIndex
from pop3d.video.reader import VideoReader, convert_frame

__all__ = ["DecodeWorker"]

FrameCallback = Callable[[int, int, np.ndarray], None]
ErrorCallback = Callable[[int, int, Exception], None]


class DecodeWorker:
    """Background decoder of one camera's video.

    Parameters
    ----------
    path : str or Path
        Video file (an original or its proxy).
    camera : int
        Camera number passed back to the callbacks.
    on_frame : callable(camera, index, image), optional
        Receives requested view-size frames; image (H, W, 3) uint8. It may
        arrive for a frame the user has already left: compare ``index``.
    on_full : callable(camera, index, image), optional
        Receives full-resolution frames asked for with :meth:`request_full`.
    on_error : callable(camera, index, exception), optional
        Receives decoding errors (they are also kept in :attr:`last_error`).
    view_size : (W, H) int, optional
        Size of the images delivered by :meth:`request` (None: full size).
    format : str
        Pixel format (``"rgb24"`` for ``QImage.Format_RGB888``, ``"bgra"``...).
    cache_frames : int
        View-size frames kept.
    full_cache_frames : int
        Full-resolution frames kept.
    read_ahead, read_behind : int
        Read-ahead window in / against the stepping direction (frames).
    threads : "auto" or int
        Decoder threads: ``"auto"`` for a single view, 1 when four run at once.
    index : VideoIndex, optional
        Prebuilt frame index (else loaded from the sidecar).
    prefetch : bool
        Fill the read-ahead window when idle. False decodes only what is
        requested (e.g. a second worker on the original video that serves
        :meth:`request_full` for the focused view while the others use proxies).
    prefetch_delay : float
        Seconds after the last request before read-ahead starts, so that while a
        user steps, decoding the window does not compete with showing the frame
        just asked for (and with the other views' workers).

    Raises
    ------
    Pop3dError
        From the constructor, if the video cannot be opened.
    """

    def __init__(self, path: str | Path, camera: int = 0, on_frame: FrameCallback | None = None,
                 on_full: FrameCallback | None = None, on_error: ErrorCallback | None = None,
                 view_size: tuple[int, int] | None = None, format: str = "rgb24",
                 cache_frames: int = 300, full_cache_frames: int = 4, read_ahead: int = 30,
                 read_behind: int = 30, threads: str | int = "auto",
                 index: VideoIndex | None = None, prefetch: bool = True,
                 prefetch_delay: float = 0.03):
        self.path, self.camera, self.format = Path(path), camera, format
        self.on_frame, self.on_full, self.on_error = on_frame, on_full, on_error
        self.read_ahead, self.read_behind = int(read_ahead), int(read_behind)
        self.prefetch = bool(prefetch)
        self.prefetch_delay = float(prefetch_delay)
        self._last_request = 0.0  # time.monotonic() of the last request()
        if self.prefetch and cache_frames < self.read_ahead + self.read_behind + 1:
            raise ValueError(f"cache_frames={cache_frames} must hold the read-ahead window "
                             f"({self.read_ahead} + {self.read_behind} + 1 frames)")
        self.cache = FrameCache(cache_frames)
        self.full_cache = FrameCache(full_cache_frames)
        self.last_error: Exception | None = None
        self._bad: dict[int, Exception] = {}  # failed frames: not prefetched again
        self._view_size = view_size
        self._generation = 0  # bumped when the view size changes
        self._cond = threading.Condition()
        self._pending: int | None = None
        self._pending_full: int | None = None
        self._cursor, self._direction = 0, 1
        self._busy = False
        self._closing = False
        self._reader: VideoReader | None = None
        self._open_error: Exception | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(threads, index),
                                        name=f"DecodeWorker-{camera}", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._open_error is not None:
            self._thread.join()
            raise self._open_error

    # -- public API (any thread) ----------------------------------------------------
    @property
    def view_size(self) -> tuple[int, int]:
        """Size (W, H) px of the images from :meth:`request`."""
        return self._view_size if self._view_size is not None else self.size

    def set_view_size(self, size: tuple[int, int] | None) -> None:
        """Change the delivered image size; the view cache is emptied."""
        with self._cond:
            if size == self._view_size:
                return
            self._view_size = size
            self._generation += 1
            self.cache.clear()
            self._cond.notify_all()

    def get(self, n: int) -> np.ndarray | None:
        """The cached view-size image of frame ``n``, or None (never decodes)."""
        return self.cache.get(n)

    def request(self, n: int) -> np.ndarray | None:
        """Ask for frame ``n`` at the view size and move the cursor there.

        Returns
        -------
        image : (H, W, 3) uint8 or None
            The image if it is cached (no callback follows); None if it will
            be delivered through ``on_frame`` (unless a newer request wins).
        """
        n = self._clip(n)
        with self._cond:
            self._bad.pop(n, None)  # an explicit request retries a failed frame
            self._move_cursor(n)
            self._last_request = time.monotonic()
            img = self.cache.get(n)
            self._pending = None if img is not None else n
            if self._pending_full is not None and self._pending_full != n:
                self._pending_full = None
            self._cond.notify_all()
        return img

    def request_full(self, n: int) -> np.ndarray | None:
        """Ask for frame ``n`` at full resolution (``on_full`` delivers it if not cached)."""
        n = self._clip(n)
        img = self.full_cache.get(n)
        self.full_cache.cursor = n
        if img is None:
            with self._cond:
                self._bad.pop(n, None)
                self._pending_full = n
                self._cond.notify_all()
        return img

    def read(self, n: int, full: bool = False, timeout: float = 60.0) -> np.ndarray:
        """Blocking read of frame ``n`` through the worker (tests, scripts, screenshots)."""
        cache = self.full_cache if full else self.cache
        n = self._clip(n)
        img = self.request_full(n) if full else self.request(n)
        with self._cond:
            ok = self._cond.wait_for(
                lambda: (img is not None) or (n in cache) or n in self._bad
                or self._closing, timeout)
            if n in self._bad:
                raise self._bad[n]
        if img is None and (not ok or self._closing):
            raise TimeoutError(f"{self.path}: frame {n} not decoded within {timeout} s")
        return img if img is not None else cache.get(n)

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until no request is pending and the read-ahead window is full."""
        with self._cond:
            return self._cond.wait_for(
                lambda: not self._busy and self._pending is None and self._pending_full is None
                and self._prefetch_target() is None, timeout)

    def close(self, timeout: float | None = 10.0) -> None:
        """Stop the thread (it finishes the frame in progress) and close the video."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._thread.join(timeout)

    def __enter__(self) -> "DecodeWorker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- helpers (caller holds the lock where noted) -----------------------------------
    def _clip(self, n: int) -> int:
        return int(min(max(int(n), 0), self.n_frames - 1))

    def _move_cursor(self, n: int) -> None:  # lock held
        if n != self._cursor:
            self._direction = 1 if n > self._cursor else -1
        self._cursor = n
        self.cache.cursor = n
        self.full_cache.cursor = n

    def _window(self) -> tuple[int, int]:
        ahead, behind = self.read_ahead, self.read_behind
        if self._direction < 0:
            ahead, behind = behind, ahead
        return max(self._cursor - behind, 0), min(self._cursor + ahead, self.n_frames - 1)

    def _prefetch_target(self) -> int | None:  # lock held
        """The most useful uncached frame near the cursor, or None."""
        if not self.prefetch:
            return None
        c, d = self._cursor, self._direction
        order = ([c] + [c + d * i for i in range(1, self.read_ahead + 1)]
                 + [c - d * i for i in range(1, self.read_behind + 1)])
        for n in order:
            if 0 <= n < self.n_frames and n not in self.cache and n not in self._bad:
                return n
        return None

    def _superseded(self, job: str, target: int) -> bool:  # lock not held
        with self._cond:
            if self._closing:
                return True
            if job == "prefetch":
                return self._pending is not None or self._pending_full is not None
            # a newer request for another frame wins; one for the same frame waits
            return ((self._pending is not None and self._pending != target)
                    or (job == "full" and self._pending_full not in (None, target)))

    # -- the thread ---------------------------------------------------------------
    def _run(self, threads, index) -> None:
        try:
            self._reader = VideoReader(self.path, threads=threads, index=index)
        except Exception as exc:  # re-raised in the constructor
            self._open_error = exc
            self._ready.set()
            return
        idx = self._reader.index
        self.index: VideoIndex = idx
        self.n_frames, self.fps, self.size = idx.n_frames, idx.fps, idx.size
        self._ready.set()
        try:
            while (job := self._next_job()) is not None:
                self._do(*job)
        finally:
            self._reader.close()  # in this thread, after the last decode

    def _next_job(self) -> tuple[str, int] | None:
        with self._cond:
            while True:
                self._busy = False
                if self._closing:
                    return None
                if self._pending is not None:
                    n, self._pending = self._pending, None
                    kind = "view"
                elif self._pending_full is not None:
                    n, self._pending_full = self._pending_full, None
                    kind = "full"
                else:
                    n = self._prefetch_target()
                    kind = "prefetch"
                    hold = self._last_request + self.prefetch_delay - time.monotonic()
                    if n is not None and hold > 0:  # let the views paint first
                        self._cond.wait(hold)
                        continue
                if n is not None:
                    self._busy = True
                    return kind, n
                self._cond.notify_all()  # idle: wake wait_idle()
                self._cond.wait()

    def _do(self, kind: str, n: int) -> None:
        try:
            image = self._decode(kind, n)
        except Exception as exc:
            with self._cond:
                self.last_error = exc
                self._bad[n] = exc
                self._cond.notify_all()
            if self.on_error is not None:
                self.on_error(self.camera, n, exc)
            return
        with self._cond:
            self._cond.notify_all()
        callback = self.on_full if kind == "full" else self.on_frame
        if image is not None and kind != "prefetch" and callback is not None:
            callback(self.camera, n, image)

    def _decode(self, kind: str, n: int) -> np.ndarray | None:
        """Decode up to frame ``n``, caching window frames on the way; None if superseded."""
        cached = (self.full_cache if kind == "full" else self.cache).get(n)
        if cached is not None:  # e.g. the same frame requested twice
            return cached
        with self._cond:
            size, gen = self._view_size, self._generation
            lo, hi = self._window()
            # keep passing frames while filling the window or stepping backward; a forward
            # jump delivers its target first (read-ahead fills in behind it afterwards)
            keep = kind == "prefetch" or self._direction < 0
        for idx, frame in self._reader.walk(n):
            if idx == n:
                if kind == "full":
                    image = convert_frame(frame, None, self.format)
                    self.full_cache.put(n, image)
                    if n not in self.cache:  # the view image comes almost for free
                        self._store(n, convert_frame(frame, size, self.format), gen)
                    return image
                image = self.cache.get(n)
                if image is None:
                    image = convert_frame(frame, size, self.format)
                    self._store(n, image, gen)
                return image if gen == self._generation else None
            if keep and lo <= idx <= hi and idx not in self.cache:
                self._store(idx, convert_frame(frame, size, self.format), gen)
            if self._superseded(kind, n):
                return None
        return None

    def _store(self, idx: int, image: np.ndarray, gen: int) -> None:
        with self._cond:
            if gen == self._generation:
                self.cache.put(idx, image)
