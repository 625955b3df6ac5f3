"""Full-resolution crops of the original videos, decoded in the background (no Qt).

Reviewing a flagged frame needs the bird at the camera's own resolution, not the
playback proxy: :func:`crop_at` decodes frame n exactly (:class:`~pop3d.video.reader.VideoReader`)
and cuts the bird's box (plus a margin) out of it. An exact 4K seek costs 0.5-3 s, so
:class:`CropPrefetcher` does this in one background thread: the crop asked for now comes
first, then the crops of the next flags (the list is replaced whenever the user moves on, so
stale work is dropped, also in the middle of a long seek), and finished crops wait in a
small cache. Arriving at a prefetched flag is then a cache hit.

Pixels follow OpenCV: ``Crop.image[j, i]`` is source pixel ``(x0 + i, y0 + j)``.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pop3d.video.reader import VideoReader, convert_frame

__all__ = ["Crop", "CropPrefetcher", "crop_at", "crop_bounds", "crop_key"]

CropCallback = Callable[["Crop"], None]
ErrorCallback = Callable[[int, int, Exception], None]


@dataclass(frozen=True, eq=False)
class Crop:
    """A rectangle of one original video frame, at the video's own resolution.

    Attributes
    ----------
    camera, frame : int
        Camera index and 0-based display-order frame index.
    x0, y0 : int
        Source pixel (OpenCV px, integer centres) of ``image[0, 0]``.
    image : (h, w, 3) uint8 RGB
        Source pixels ``[y0:y0 + h, x0:x0 + w]``, not scaled.
    source_size : (W, H) int
        Size of the whole source frame, px.
    key : tuple
        The :func:`crop_key` it was asked for with.
    """

    camera: int
    frame: int
    x0: int
    y0: int
    image: np.ndarray
    source_size: tuple[int, int]
    key: tuple = ()

    @property
    def width(self) -> int:
        """Crop width in source px."""
        return int(self.image.shape[1])

    @property
    def height(self) -> int:
        """Crop height in source px."""
        return int(self.image.shape[0])


def crop_key(camera: int, frame: int, box) -> tuple:
    """Cache key of a crop request: camera, frame and the box rounded to 0.1 px."""
    b = tuple(round(float(v), 1) for v in np.asarray(box, float).reshape(4))
    return int(camera), int(frame), b


def crop_bounds(box, size, margin: float = 0.25, min_side: int = 48) -> tuple[int, int, int, int]:
    """Integer source rectangle around a bird's box.

    Parameters
    ----------
    box : (4,) float
        x, y, w, h px (OpenCV px of the original image; x, y the top-left corner).
    size : (W, H) int
        Source frame size, px.
    margin : float
        Added on every side, as a share of the box's longer side.
    min_side : int
        Smallest crop side, px (a tiny box still gives a judgeable crop).

    Returns
    -------
    x0, y0, x1, y1 : int
        Source pixel columns ``x0 .. x1-1`` and rows ``y0 .. y1-1``, inside the frame.
    """
    x, y, w, h = (float(v) for v in np.asarray(box, float).reshape(4))
    W, H = int(size[0]), int(size[1])
    if not all(math.isfinite(v) for v in (x, y, w, h)):
        raise ValueError(f"crop box must be finite, got {box!r}")
    m = margin * max(w, h, 0.0)
    half_w, half_h = max(w / 2 + m, min_side / 2), max(h / 2 + m, min_side / 2)
    cx, cy = x + w / 2, y + h / 2
    x0, x1 = math.floor(cx - half_w + 0.5), math.ceil(cx + half_w + 0.5)
    y0, y1 = math.floor(cy - half_h + 0.5), math.ceil(cy + half_h + 0.5)
    x0, y0 = min(max(x0, 0), W - 1), min(max(y0, 0), H - 1)
    return x0, y0, max(min(x1, W), x0 + 1), max(min(y1, H), y0 + 1)


def crop_at(reader: VideoReader, frame: int, box, camera: int = 0, margin: float = 0.25,
            stop: Callable[[], bool] | None = None) -> Crop | None:
    """Decode ``frame`` exactly and cut the box (plus margin) out at full resolution.

    Parameters
    ----------
    reader : VideoReader
        The ORIGINAL video of the camera (not its proxy).
    frame : int
        Display-order frame index.
    box : (4,) float
        x, y, w, h px of the original image.
    camera : int
        Stored in the result.
    margin : float
        See :func:`crop_bounds`.
    stop : callable, optional
        Checked after every decoded frame on the way (a seek decodes up to a GOP);
        True abandons the decode and returns None. The reader stays consistent.

    Returns
    -------
    Crop or None
    """
    x0, y0, x1, y1 = crop_bounds(box, reader.size, margin)
    decoded = None
    for idx, av_frame in reader.walk(int(frame)):
        if idx == frame:
            decoded = av_frame
            break
        if stop is not None and stop():
            return None
    rgb = convert_frame(decoded, None, "rgb24")
    return Crop(int(camera), int(frame), x0, y0, np.ascontiguousarray(rgb[y0:y1, x0:x1]),
                tuple(reader.size), crop_key(camera, frame, box))


class CropPrefetcher:
    """Full-resolution crops of several cameras' original videos, made in one background thread.

    Parameters
    ----------
    videos : list of (str or Path or None)
        (C,) original video per camera (None: no crops for that camera).
    on_crop : callable(Crop), optional
        Called **in the worker thread** for every crop asked for with :meth:`request`
        that was not cached (a Qt app forwards it with a queued signal).
    on_error : callable(camera, frame, exception), optional
        Decoding errors (also kept in :attr:`errors`).
    capacity : int
        Crops kept (least recently used go first).
    margin : float
        See :func:`crop_bounds`.
    threads : "auto" or int
        Decoder threads of each reader.

    Notes
    -----
    Readers are opened in the worker thread, on first use, and closed there.
    """

    def __init__(self, videos: Iterable, on_crop: CropCallback | None = None,
                 on_error: ErrorCallback | None = None, capacity: int = 48, margin: float = 0.25,
                 threads: str | int = "auto") -> None:
        self.videos = [None if v is None else Path(v) for v in videos]
        self.on_crop, self.on_error = on_crop, on_error
        self.capacity, self.margin, self.threads = max(1, int(capacity)), float(margin), threads
        self.errors: dict[tuple, Exception] = {}
        self.decoded = 0  # crops decoded so far (hits are not counted)
        self._cache: OrderedDict[tuple, Crop] = OrderedDict()
        self._cond = threading.Condition()
        self._request: tuple | None = None  # (key, box)
        self._prefetch: list[tuple] = []  # [(key, box)], most wanted first
        self._generation = 0  # bumped whenever the prefetch list is replaced
        self._busy = self._closing = False
        self._thread = threading.Thread(target=self._run, name="CropPrefetcher", daemon=True)
        self._thread.start()

    # -- any thread --------------------------------------------------------------
    def get(self, camera: int, frame: int, box) -> Crop | None:
        """The cached crop, or None (never decodes)."""
        key = crop_key(camera, frame, box)
        with self._cond:
            crop = self._cache.get(key)
            if crop is not None:
                self._cache.move_to_end(key)
            return crop

    def request(self, camera: int, frame: int, box) -> Crop | None:
        """The crop now if cached; else None, it is decoded next and ``on_crop`` delivers it.

        A newer request replaces a pending one (and stops its decode). A crop whose decode
        failed (see :attr:`errors`) is not asked for again until :meth:`clear`.
        """
        crop = self.get(camera, frame, box)
        key = crop_key(camera, frame, box)
        with self._cond:
            if key in self.errors:  # failed once: not retried on every redraw (clear() forgets)
                return None
            self._request = None if crop is not None else (key, box)
            self._cond.notify_all()
        return crop

    def prefetch(self, items: Iterable[tuple[int, int, object]]) -> int:
        """Replace the prefetch list by ``items`` ((camera, frame, box), most wanted first).

        Items already cached, without a video or with a non-finite box are skipped; work
        on an item no longer listed stops. Returns the number queued.
        """
        todo = []
        for cam, frame, box in items:
            if self.videos[cam] is None or box is None or not np.isfinite(box).all():
                continue
            key = crop_key(cam, frame, box)
            if key not in self._cache and key not in self.errors:
                todo.append((key, np.asarray(box, float)))
        with self._cond:
            self._prefetch = todo
            self._generation += 1
            self._cond.notify_all()
        return len(todo)

    def clear(self) -> None:
        """Forget every cached crop (and error), e.g. after the videos changed on disk."""
        with self._cond:
            self._cache.clear()
            self.errors.clear()

    def cached(self) -> list[tuple]:
        """Keys of the cached crops."""
        with self._cond:
            return list(self._cache)

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until nothing is requested, queued or being decoded."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._busy and self._request is None
                                       and not self._prefetch, timeout)

    def close(self, timeout: float | None = 10.0) -> None:
        """Stop the thread (the decode in progress is abandoned) and close the videos."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._thread.join(timeout)

    # -- the thread ----------------------------------------------------------------
    def _run(self) -> None:
        readers: dict[int, VideoReader] = {}
        try:
            while (job := self._next_job()) is not None:
                self._do(readers, *job)
        finally:
            for r in readers.values():
                r.close()

    def _next_job(self):
        with self._cond:
            while True:
                self._busy = False
                if self._closing:
                    return None
                if self._request is not None:
                    (key, box), self._request = self._request, None
                    kind = "request"
                elif self._prefetch:
                    key, box = self._prefetch.pop(0)
                    kind = "prefetch"
                else:
                    self._cond.notify_all()  # idle: wake wait_idle()
                    self._cond.wait()
                    continue
                if key in self._cache and kind == "prefetch":
                    continue
                self._busy = True
                return kind, key, box, self._generation

    def _stale(self, kind: str, key: tuple, gen: int) -> bool:
        with self._cond:
            if self._closing:
                return True
            if self._request is not None and self._request[0] == key:
                return False  # the crop being made is the one asked for: finish it
            if kind == "request":  # a newer request for another crop wins
                return self._request is not None
            if self._request is not None:  # a request always goes before prefetching
                return True
            return gen != self._generation and all(k != key for k, _ in self._prefetch)

    def _do(self, readers: dict, kind: str, key: tuple, box, gen: int) -> None:
        cam, frame, _ = key
        try:
            crop = self._cache.get(key)
            if crop is None:
                if cam not in readers:
                    readers[cam] = VideoReader(self.videos[cam], threads=self.threads)
                crop = crop_at(readers[cam], frame, box, cam, self.margin,
                               stop=lambda: self._stale(kind, key, gen))
                if crop is None:  # abandoned: a prefetch item still wanted goes back to the front
                    self._requeue(kind, key, box, gen)
                    return
                self._store(key, crop)
        except Exception as exc:  # noqa: BLE001 - any decode failure is reported, the thread lives on
            with self._cond:
                self.errors[key] = exc
            if self.on_error is not None:
                self.on_error(cam, frame, exc)
            return
        with self._cond:  # asked for while it was being prefetched: deliver it
            if self._request is not None and self._request[0] == key:
                self._request, kind = None, "request"
        if kind == "request" and self.on_crop is not None:
            self.on_crop(crop)

    def _requeue(self, kind: str, key: tuple, box, gen: int) -> None:
        with self._cond:
            if kind == "prefetch" and not self._closing and gen == self._generation:
                self._prefetch.insert(0, (key, box))

    def _store(self, key: tuple, crop: Crop) -> None:
        with self._cond:
            self._cache[key] = crop
            self._cache.move_to_end(key)
            self.decoded += 1
            while len(self._cache) > self.capacity:
                self._cache.popitem(last=False)
            self._cond.notify_all()
