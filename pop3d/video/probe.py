"""One place that opens a video with PyAV for what is not frame-exact seeking.

* :func:`probe_video`: the header of a video's first stream (size, frame rate, frame
  count) after :func:`pop3d.video.index.check_container` has checked the file's
  structure without decoding.
* :func:`iter_frames`: one sequential decode, frame ``n`` being the n-th frame in
  presentation order (what the decoder returns, as :class:`pop3d.video.VideoReader`
  numbers them), as numpy images; for scans over a whole video (LED signal, board
  views, marker blobs, the static background).
* :func:`h264_writer`: an H.264 MP4 writer (synthetic and demo videos).

Frame-exact random access stays in :mod:`pop3d.video.index` / :mod:`pop3d.video.reader`.
Every error names the file: :class:`~pop3d.errors.FormatError` (exit code 2).

PyAV is imported inside the functions, not at the top: ``pop3d.checks`` and
``pop3d.io.calibration`` import this module and ``pop3d --help`` imports them; ``import av``
costs about 0.1 s there (``python -X importtime``).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..errors import FormatError, Pop3dError

__all__ = ["VideoInfo", "probe_video", "iter_frames", "check_container", "video_stat", "H264Writer",
           "h264_writer", "backend_version", "NTSC_RATE"]

NTSC_RATE = Fraction(30000, 1001)
"""29.97 Hz, the 3D-POP cameras' frame rate."""

_MP4_SUFFIXES = (".mp4", ".mov", ".m4v")
_FIRST_BOXES = {b"ftyp", b"moov", b"mdat", b"free", b"skip", b"wide", b"pnot", b"uuid", b"junk"}


def check_container(path: str | Path) -> None:
    """Check a video file's structure before FFmpeg parses it.

    A zero-byte file is refused; for MP4/MOV files the top-level boxes are walked
    (a few reads, no decoding): each must fit in the file and a ``moov`` (index) box
    must be present, so a truncated copy or a file that is not a video is refused
    here instead of being half-read (or crashing FFmpeg) later.

    Raises
    ------
    FormatError
        Naming the file and what is wrong (zero bytes, not an MP4, truncated).
    """
    path = Path(path)
    size = video_stat(path).st_size
    if size == 0:
        raise FormatError(path, "video file is empty (0 bytes)")
    if path.suffix.lower() not in _MP4_SUFFIXES:
        return
    types: list[bytes] = []
    with path.open("rb") as fh:
        pos = 0
        while pos < size and len(types) < 100000:
            fh.seek(pos)
            head = fh.read(16)
            if len(head) < 8:
                raise FormatError(path, f"truncated MP4: {size - pos} stray byte(s) at byte {pos}")
            n, kind = int.from_bytes(head[:4], "big"), head[4:8]
            if not all(32 <= b < 127 for b in kind) or (pos == 0 and kind not in _FIRST_BOXES):
                raise FormatError(path, f"not an MP4 video (no valid box at byte {pos})")
            if n == 1:
                n = int.from_bytes(head[8:16], "big") if len(head) == 16 else 0
            elif n == 0:
                n = size - pos
            if n < 8:
                raise FormatError(path, f"not an MP4 video (box {kind.decode()!r} at byte {pos} "
                                        f"has size {n})")
            if pos + n > size:
                raise FormatError(path, f"truncated video: box {kind.decode()!r} at byte {pos} needs "
                                        f"{n} bytes, the file ends {pos + n - size} bytes early")
            types.append(kind)
            pos += n
    if b"moov" not in types:
        raise FormatError(path, "incomplete video: no 'moov' (index) box; the recording or "
                                "copy did not finish")


def video_stat(path: Path) -> os.stat_result:
    """``path.stat()``; a missing file is a Pop3dError naming it."""
    try:
        return path.stat()
    except FileNotFoundError:
        raise Pop3dError(f"{path}: video file not found") from None


@dataclass(frozen=True)
class VideoInfo:
    """The header of a video's first video stream.

    Attributes
    ----------
    path : Path
    size : (W, H) int, px
    fps : float or None
        Average frame rate, Hz (None when the header has none).
    n_frames : int
        Frames the header claims (0 when it does not say; decode to count).
    """

    path: Path
    size: tuple[int, int]
    fps: float | None
    n_frames: int


def _av_errors() -> tuple[type[BaseException], ...]:
    import av

    return (av.FFmpegError, OSError, ValueError, UnicodeDecodeError)


def _not_readable(path: Path, exc: BaseException) -> FormatError:
    return FormatError(path, f"not a readable video ({' '.join(str(exc).split())[:120]})")


def probe_video(path: str | Path) -> VideoInfo:
    """Size, frame rate and frame count of ``path``'s first video stream, without decoding.

    Raises
    ------
    Pop3dError
        Naming the file when it does not exist.
    FormatError
        Naming the file: empty, truncated, not a video, no video stream, no frame size.
    """
    import av

    path = Path(path)
    check_container(path)
    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                raise FormatError(path, "no video stream")
            s = c.streams.video[0]
            size = (int(s.codec_context.width), int(s.codec_context.height))
            rate = s.average_rate
            n = int(s.frames or 0)
    except FormatError:
        raise
    except _av_errors() as exc:
        raise _not_readable(path, exc) from None
    if min(size) <= 0:
        raise FormatError(path, "video stream has no frame size")
    return VideoInfo(path, size, float(rate) if rate else None, n)


def iter_frames(path: str | Path, fmt: str = "rgb24", step: int = 1,
                threads: bool = False) -> Iterator[tuple[int, np.ndarray]]:
    """Decode ``path`` once from the start: ``(n, image)`` for every ``step``-th frame.

    Parameters
    ----------
    path : str or Path
    fmt : str
        PyAV pixel format of the images: ``"rgb24"`` gives (H, W, 3) uint8 RGB,
        ``"gray"`` (H, W) uint8, ``"bgr24"`` (H, W, 3) uint8 BGR.
    step : int
        Yield frames 0, step, 2 step, ... (all are decoded; the others are not converted).
    threads : bool
        Let FFmpeg decode with frame threads (faster on long videos, same frames).

    Yields
    ------
    n : int, the 0-based frame number in presentation order.
    image : numpy array as ``fmt`` says.

    Raises
    ------
    FormatError
        Naming the file when it cannot be opened (missing included), has no video stream,
        or breaks off.
    """
    import av

    path = Path(path)
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    try:
        container = av.open(str(path))
    except _av_errors() as exc:
        raise _not_readable(path, exc) from None
    with container:
        if not container.streams.video:
            raise FormatError(path, "no video stream")
        stream = container.streams.video[0]
        if threads:
            stream.thread_type = "AUTO"
        try:
            for n, frame in enumerate(container.decode(stream)):
                if n % step == 0:
                    yield n, frame.to_ndarray(format=fmt)
        except av.FFmpegError as exc:
            raise _not_readable(path, exc) from None


class H264Writer:
    """Frames appended to an open H.264 stream (see :func:`h264_writer`)."""

    def __init__(self, container, stream) -> None:
        self._container = container
        self._stream = stream
        self.n_written = 0

    def write(self, image: np.ndarray, fmt: str = "rgb24", pts: int | None = None) -> None:
        """Encode one frame: ``image`` in PyAV pixel format ``fmt`` ((H, W, 3) uint8 for rgb24/bgr24,
        a yuv420p plane stack for yuv420p); ``pts`` in the stream's time base (default: the frame number)."""
        import av

        frame = av.VideoFrame.from_ndarray(image, format=fmt)
        frame.pts = self.n_written if pts is None else int(pts)
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.n_written += 1

    def _flush(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)


@contextmanager
def h264_writer(path: str | Path, size: tuple[int, int], rate: Fraction = NTSC_RATE,
                options: dict[str, str] | None = None, time_base: Fraction | None = None,
                container_format: str | None = None) -> Iterator[H264Writer]:
    """Write an H.264 (yuv420p) video; the stream is flushed when the block ends.

    Parameters
    ----------
    path : str or Path
    size : (W, H) int, px, even numbers.
    rate : Fraction, frames per second (default 30000/1001).
    options : dict, libx264 options (e.g. ``{"crf": "18", "preset": "veryfast", "bf": "2"}``).
    time_base : Fraction, optional
        Of the stream and codec (default 1/rate: ``pts`` = frame number).
    container_format : str, optional, e.g. ``"mp4"`` (default: from the suffix).
    """
    import av

    tb = time_base if time_base is not None else 1 / Fraction(rate)
    with av.open(str(path), "w", format=container_format) as out:
        stream = out.add_stream("libx264", rate=rate)
        stream.width, stream.height, stream.pix_fmt = int(size[0]), int(size[1]), "yuv420p"
        if time_base is not None:
            stream.time_base = tb
        stream.codec_context.time_base = tb
        stream.options = dict(options or {})
        writer = H264Writer(out, stream)
        yield writer
        writer._flush()


def backend_version() -> str:
    """PyAV's version (for provenance records)."""
    import av

    return str(av.__version__)
