"""ProxyBuilder: make missing low-resolution proxies in the background, with progress.

Wraps :func:`pop3d.video.proxy.make_proxies` in a worker thread (PyAV releases
the GIL while it decodes and encodes, so the GUI stays responsive). Progress,
completion and failure reach the GUI thread as queued Qt signals. Proxies are
written atomically by pop3d, so a cancelled or crashed run leaves no proxy
that could be mistaken for a finished one.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from pathlib import Path

from PySide6 import QtCore

from pop3d.errors import Pop3dError

__all__ = ["ProxyBuilder", "needs_proxy"]


def needs_proxy(size, width: int = 960) -> bool:
    """Whether a video of ``size`` (W, H) px is worth a proxy ``width`` px wide."""
    return int(size[0]) > width


class ProxyBuilder(QtCore.QObject):
    """Build the proxies of some videos once, off the GUI thread.

    Parameters
    ----------
    videos : list of (int camera, Path original)
        The cameras whose proxy is missing.
    folder : Path
        Where proxies go (the workspace's ``proxies/``).
    width : int
        Proxy width in px.

    Signals
    -------
    progress(int done, int total)
        Frames encoded so far, over all videos.
    finished(object proxies)
        dict camera -> proxy Path, when all are made.
    failed(str message)
    """

    progress = QtCore.Signal(int, int)
    finished = QtCore.Signal(object)
    failed = QtCore.Signal(str)

    def __init__(self, videos: Iterable[tuple[int, str | Path]], folder: str | Path, width: int = 960,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.videos = [(int(c), Path(p)) for c, p in videos]
        self.folder = Path(folder)
        self.width = int(width)
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        self._last = -1

    def start(self) -> None:
        """Start the background thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="ProxyBuilder", daemon=True)
            self._thread.start()

    def cancel(self, wait: float | None = 10.0) -> None:
        """Stop after the frame in progress; nothing half-made is kept."""
        self._cancel.set()
        if self._thread is not None:
            self._thread.join(wait)

    def _run(self) -> None:
        from pop3d.video.proxy import ProxyCancelled, make_proxies  # lazy: imports av (~125-200 ms), only for proxies

        try:
            paths = make_proxies([p for _, p in self.videos], self.folder, self.width,
                                 progress=self._on_progress, cancel=self._cancel, threads=1)
        except ProxyCancelled:
            return
        except (Pop3dError, OSError) as exc:
            self.failed.emit(str(exc))
            return
        self.finished.emit({c: p for (c, _), p in zip(self.videos, paths)})

    def _on_progress(self, done: int, total: int) -> None:
        pct = int(100 * done / max(total, 1))
        if pct != self._last:  # at most 101 signals
            self._last = pct
            self.progress.emit(done, total)
