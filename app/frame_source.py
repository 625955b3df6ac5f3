"""FrameSource: the Qt side of one camera's :class:`pop3d.video.worker.DecodeWorker`.

The worker decodes in its own thread and calls back in that thread; this
adapter turns the callbacks into Qt signals delivered to the GUI thread
(queued connections), so widgets are only ever touched on the GUI thread.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6 import QtCore

__all__ = ["FrameSource", "view_size_for"]


def view_size_for(size, max_width: int = 960) -> tuple[int, int]:
    """Decode size for a video of ``size`` (W, H): the original, or scaled to ``max_width``.

    Both sides are kept even (the decoder's reformat prefers it).
    """
    w, h = int(size[0]), int(size[1])
    max_width = max(2, int(max_width) // 2 * 2)
    if w <= max_width:
        return w, h
    s = max_width / w
    return max_width, max(2, int(round(h * s / 2)) * 2)


class FrameSource(QtCore.QObject):
    """Decoded frames of one camera, delivered on the GUI thread.

    Parameters
    ----------
    path : str or Path
        Video file played back (the proxy when there is one, else the original).
    camera : int
        Camera index (passed back in the signals).
    max_width : int
        Frames are decoded at most this wide (the decoder scales them).
    worker_kwargs : dict, optional
        Passed to ``DecodeWorker`` (cache size, read-ahead, threads).
    original : str or Path, optional
        The original video when ``path`` is a proxy: full-resolution frames
        (:meth:`request_full`) come from it, through a second worker opened on first use.
    parent : QObject, optional

    Signals
    -------
    frame_ready(int frame, object image)
        A frame asked for with :meth:`request` that was not cached;
        image (H, W, 3) uint8 RGB.
    full_ready(int frame, object image)
        A full-resolution frame asked for with :meth:`request_full`.
    failed(int frame, str message)
        Decoding failed.
    """

    frame_ready = QtCore.Signal(int, object)
    full_ready = QtCore.Signal(int, object)
    failed = QtCore.Signal(int, str)
    _from_worker = QtCore.Signal(int, int, object)
    _full_from_worker = QtCore.Signal(int, int, object)
    _error_from_worker = QtCore.Signal(int, int, str)

    def __init__(self, path: str | Path, camera: int = 0, max_width: int = 960, worker_kwargs: dict | None = None,
                 original: str | Path | None = None, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        # lazy: the decoder imports av (~200 ms on top of the window's modules, benchmarks/bench_app_imports.py),
        # which a session without videos never needs
        from pop3d.video.index import load_index
        from pop3d.video.worker import DecodeWorker

        self.path = Path(path)
        self.camera = int(camera)
        self.max_width = int(max_width)
        index = load_index(self.path)
        kwargs = dict(threads=1, cache_frames=240, read_ahead=30, read_behind=30)
        kwargs.update(worker_kwargs or {})
        self._from_worker.connect(self._deliver, QtCore.Qt.ConnectionType.QueuedConnection)
        self._error_from_worker.connect(self._deliver_error, QtCore.Qt.ConnectionType.QueuedConnection)
        self._full_from_worker.connect(self._deliver_full, QtCore.Qt.ConnectionType.QueuedConnection)
        self.original = None if original is None else Path(original)
        self.worker = DecodeWorker(self.path, camera=self.camera, on_frame=self._on_frame,
                                   on_full=self._on_full, on_error=self._on_error, index=index,
                                   view_size=view_size_for(index.size, max_width), **kwargs)
        self._full_worker = None
        self._step_delay = self.worker.prefetch_delay

    def set_playing(self, playing: bool) -> None:
        """During playback read ahead at once; when stepping, let the views paint first."""
        self.worker.prefetch_delay = 0.0 if playing else self._step_delay

    @property
    def full_size(self) -> tuple[int, int]:
        """Size (W, H) of the full-resolution frames (the original's when known)."""
        if self.original is not None and self._full_worker is not None:
            return tuple(self._full_worker.size)
        return self.size

    @property
    def decoded_size(self) -> tuple[int, int]:
        """Size (W, H) of the frames :meth:`request` delivers."""
        return tuple(self.worker.view_size)

    def fit_width(self, width_px: int) -> bool:
        """Decode at about ``width_px`` wide (the view's size; at most ``max_width``, at least 64).

        Returns True when the decode size changed (the cache was emptied: ask again).
        """
        size = view_size_for(self.size, min(self.max_width, max(64, int(width_px))))
        if size == self.decoded_size:
            return False
        self.worker.set_view_size(size)
        return True

    def request_full(self, frame: int) -> np.ndarray | None:
        """Ask for ``frame`` at full resolution: the image if cached, else ``full_ready`` later."""
        return self._full().request_full(int(frame))

    def _full(self):
        if self.original is None or self.original == self.path:
            return self.worker
        if self._full_worker is None:
            from pop3d.video.worker import DecodeWorker  # lazy: av (see __init__)

            self._full_worker = DecodeWorker(self.original, camera=self.camera, on_full=self._on_full,
                                             on_error=self._on_error, cache_frames=3, read_ahead=1,
                                             read_behind=1, threads="auto")
        return self._full_worker

    @property
    def n_frames(self) -> int:
        """Frames in the video."""
        return int(self.worker.n_frames)

    @property
    def size(self) -> tuple[int, int]:
        """Size (W, H) of the video file in px."""
        return tuple(self.worker.size)

    def request(self, frame: int) -> np.ndarray | None:
        """Ask for ``frame``: the image now if cached, else None and ``frame_ready`` later."""
        return self.worker.request(int(frame))

    def read(self, frame: int, timeout: float = 30.0) -> np.ndarray:
        """Blocking read (benchmarks and screenshots)."""
        return self.worker.read(int(frame), timeout=timeout)

    def close(self) -> None:
        """Stop the decode thread and close the video."""
        for w in (self.worker, self._full_worker):
            if w is not None:
                w.on_frame = w.on_full = w.on_error = None
                w.close()

    # worker thread -> GUI thread
    def _on_frame(self, _camera: int, frame: int, image: np.ndarray) -> None:
        self._from_worker.emit(self.camera, int(frame), image)

    def _on_full(self, _camera: int, frame: int, image: np.ndarray) -> None:
        self._full_from_worker.emit(self.camera, int(frame), image)

    def _on_error(self, _camera: int, frame: int, exc: Exception) -> None:
        self._error_from_worker.emit(self.camera, int(frame), str(exc))

    @QtCore.Slot(int, int, object)
    def _deliver(self, _camera: int, frame: int, image) -> None:
        self.frame_ready.emit(frame, image)

    @QtCore.Slot(int, int, object)
    def _deliver_full(self, _camera: int, frame: int, image) -> None:
        self.full_ready.emit(frame, image)

    @QtCore.Slot(int, int, str)
    def _deliver_error(self, _camera: int, frame: int, message: str) -> None:
        self.failed.emit(frame, message)
