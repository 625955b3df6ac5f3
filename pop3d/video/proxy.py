"""Low-resolution proxies for playback and scrubbing, frames 1:1 with the original.

A proxy is an H.264 mp4 (PyAV's bundled libx264, CRF 20, a keyframe every 10
frames, no B-frames) scaled to ``width`` px (default 960, i.e. 960x540 for 4K).
Frame n of the proxy is frame n of the original: frames are decoded in display
order and re-encoded with the original's own timestamps, so start time and
timestamp gaps are kept too; the finished proxy's index is checked against the
original's before it is moved into place (atomically).

Proxies live in the workspace (``POP3DAP_Data/proxies/``), named after the
source's name, size and modification time, so an edited or replaced video gets
a new proxy and a stale one is never used.

Coordinates: with ``sx, sy = proxy_scale(original_size, proxy_size)``,
``x_proxy = (x + 0.5) * sx - 0.5`` (:func:`pop3d.camera.scale_pixels`), and back
with ``scale_pixels(px, 1 / sx, 1 / sy)``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import av
import numpy as np
from av.video.frame import PictureType

from pop3d.atomic import atomic_write
from pop3d.camera import scale_pixels
from pop3d.errors import Pop3dError
from pop3d.video.index import load_index
from pop3d.video.reader import VideoReader

__all__ = ["make_proxy", "make_proxies", "proxy_path", "find_proxy", "proxy_size",
           "proxy_scale", "to_proxy_px", "from_proxy_px", "ProxyCancelled"]

ProgressCallback = Callable[[int, int], None]


class ProxyCancelled(Exception):
    """Raised by :func:`make_proxy` when its ``cancel`` event is set (nothing is written)."""


def proxy_size(size: tuple[int, int], width: int = 960) -> tuple[int, int]:
    """Proxy frame size (W, H) px for an original of ``size``: ``width`` wide, even height."""
    w, h = size
    return int(width), max(2, int(round(h * width / w / 2)) * 2)


def proxy_scale(original_size: tuple[int, int], proxy_size: tuple[int, int]) -> tuple[float, float]:
    """Scale factors (sx, sy) = proxy size / original size."""
    return proxy_size[0] / original_size[0], proxy_size[1] / original_size[1]


def to_proxy_px(px, original_size, proxy_size) -> np.ndarray:
    """Original px (..., 2) -> proxy px (..., 2), pixel-centre aware."""
    return scale_pixels(px, *proxy_scale(original_size, proxy_size))


def from_proxy_px(px, original_size, proxy_size) -> np.ndarray:
    """Proxy px (..., 2) -> original px (..., 2), pixel-centre aware."""
    sx, sy = proxy_scale(original_size, proxy_size)
    return scale_pixels(px, 1 / sx, 1 / sy)


def _folder(where) -> Path:
    """The proxy folder of a Workspace (``proxies/``) or a plain folder."""
    if hasattr(where, "path"):
        return where.path("proxies", "x").parent
    return Path(where)


def proxy_path(where, src: str | Path, width: int = 960) -> Path:
    """Where the proxy of ``src`` goes.

    Parameters
    ----------
    where : Workspace or str or Path
        A :class:`pop3d.workspace.Workspace` (its ``proxies/`` folder) or a folder.
    src : str or Path
        The original video.
    width : int
        Proxy width in px.
    """
    src = Path(src)
    st = src.stat()
    return _folder(where) / f"{src.stem}-{st.st_size}-{st.st_mtime_ns}-w{width}.mp4"


def find_proxy(where, src: str | Path, width: int = 960) -> Path | None:
    """The existing, current proxy of ``src``, or None."""
    path = proxy_path(where, src, width)
    return path if path.exists() else None


def make_proxy(src: str | Path, dst: str | Path, width: int = 960,
               progress: ProgressCallback | None = None, cancel: threading.Event | None = None,
               threads: str | int = "auto", crf: int = 20, gop: int = 10,
               preset: str = "veryfast") -> Path:
    """Write a scaled H.264 copy of ``src`` whose frame n is the original's frame n.

    Parameters
    ----------
    src : str or Path
        Original video.
    dst : str or Path
        Proxy file (``.mp4``); written atomically, its folder is created.
    width : int
        Proxy width in px (height follows the aspect ratio, even).
    progress : callable(done, total), optional
        Called after each frame with frames done and total F.
    cancel : threading.Event, optional
        When set, stop and raise :class:`ProxyCancelled`; ``dst`` is not touched.
    threads : "auto" or int
        Decoder and encoder threads (1 leaves the other core to the UI).
    crf, gop, preset
        libx264 quality, keyframe interval (frames) and speed preset.

    Returns
    -------
    dst : Path
    """
    src, dst = Path(src), Path(dst)
    with VideoReader(src, threads=threads) as reader:
        index = reader.index
        size = proxy_size(index.size, width)
        with atomic_write(dst, "wb") as fh:
            _encode(reader, fh, size, progress, cancel, threads, crf, gop, preset)
    check = load_index(dst)
    if check.n_frames != index.n_frames or not np.allclose(
            check.times, index.times, rtol=0, atol=0.25 / float(index.fps)):
        dst.unlink(missing_ok=True)
        raise Pop3dError(f"{src}: proxy frames do not match the original "
                         f"({check.n_frames} vs {index.n_frames} frames)")
    return dst


def _encode(reader: VideoReader, fh, size, progress, cancel, threads, crf, gop, preset) -> None:
    """Decode every frame of ``reader`` in display order, scale and encode into ``fh``."""
    index = reader.index
    with av.open(fh, "w", format="mp4") as out:
        stream = out.add_stream("libx264", rate=index.fps)
        stream.width, stream.height, stream.pix_fmt = size[0], size[1], "yuv420p"
        stream.time_base = stream.codec_context.time_base = index.time_base
        stream.options = {"crf": str(crf), "preset": preset, "g": str(gop), "bf": "0",
                          "threads": "0" if threads == "auto" else str(threads)}
        total = index.n_frames
        for n, frame in reader.frames(0):
            if cancel is not None and cancel.is_set():
                raise ProxyCancelled(f"{reader.path}: proxy cancelled at frame {n}")
            small = frame.reformat(width=size[0], height=size[1], format="yuv420p")
            small.pts, small.time_base = int(index.pts[n]), index.time_base
            small.pict_type = PictureType.NONE  # let the encoder place keyframes every `gop`
            out.mux(stream.encode(small))
            if progress is not None:
                progress(n + 1, total)
        out.mux(stream.encode(None))


def make_proxies(videos: Sequence[str | Path], where, width: int = 960,
                 progress: ProgressCallback | None = None,
                 cancel: threading.Event | None = None, force: bool = False,
                 threads: str | int = "auto") -> list[Path]:
    """Make the missing proxies of several videos (e.g. a sequence's cameras).

    Parameters
    ----------
    videos : sequence of path
        (C,) original videos.
    where : Workspace or path
        Workspace or folder for the proxies (see :func:`proxy_path`).
    progress : callable(done, total), optional
        Frames done / total over all videos that need a proxy.
    force : bool
        Remake proxies that already exist.

    Returns
    -------
    proxies : list of Path
        (C,) proxy per video, in order.
    """
    targets = [(Path(v), proxy_path(where, v, width)) for v in videos]
    todo = [(v, p) for v, p in targets if force or not p.exists()]
    total = sum(load_index(v).n_frames for v, _ in todo)
    done = 0
    for video, path in todo:
        def step(k, n, base=done):
            if progress is not None:
                progress(base + k, total)
        make_proxy(video, path, width, progress=step, cancel=cancel, threads=threads)
        done += load_index(video).n_frames
    return [p for _, p in targets]
