"""Frame index of a video: presentation timestamps and keyframes, cached in a sidecar.

Frame n of a video is the n-th frame in presentation (display) order: the
packet timestamps (pts) are sorted and index 0 is the smallest pts. This is
never computed as time x fps, which breaks on 29.97 fps clocks, non-zero start
times and dropped frames.

Building the index demuxes the whole file once (no decoding). The result is
stored in a small ``.npz`` sidecar next to the video (``.<name>.pop3d-index.npz``)
or, when that folder cannot be written, in a cache folder
(``$POP3D_CACHE_DIR`` or ``~/.cache/pop3d/video-index``). A sidecar is used only
while the video's size and modification time match the ones stored in it.
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from dataclasses import dataclass
from functools import cached_property
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from pop3d.atomic import atomic_write
from pop3d.errors import EnvironmentProblem, FormatError

from .probe import check_container, video_stat

__all__ = ["VideoIndex", "build_index", "load_index", "sidecar_path", "cache_dir", "check_container"]

_VERSION = 1


@dataclass(frozen=True, eq=False)
class VideoIndex:
    """Timestamps and keyframes of the first video stream of a file.

    Attributes
    ----------
    path : Path
        The video file.
    pts : (F,) int64
        Presentation timestamps in stream ticks (``time_base``), ascending;
        ``pts[n]`` is frame n.
    keyframe : (F,) bool
        True where frame n is a keyframe (decoding can start there).
    time_base : Fraction
        Seconds per tick.
    size : (W, H) int
        Frame size in px.
    fps : Fraction
        Nominal frame rate in Hz, from the median timestamp step.
    file_size : int
        Size of the video in bytes when the index was built.
    mtime_ns : int
        Modification time of the video (ns) when the index was built.
    codec : str
        Codec name (e.g. ``h264``).
    """

    path: Path
    pts: np.ndarray
    keyframe: np.ndarray
    time_base: Fraction
    size: tuple[int, int]
    fps: Fraction
    file_size: int
    mtime_ns: int
    codec: str = ""

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.pts.size)

    @cached_property
    def key_indices(self) -> np.ndarray:
        """Frame indices of the keyframes; (NK,) int64, ascending."""
        return np.flatnonzero(self.keyframe)

    @property
    def times(self) -> np.ndarray:
        """Presentation time of each frame relative to frame 0; (F,) float64, s."""
        return (self.pts - self.pts[0]) * float(self.time_base)

    def keyframe_before(self, n: int) -> int:
        """Index of the last keyframe at or before frame ``n`` (0 if there is none)."""
        keys = self.key_indices
        i = int(np.searchsorted(keys, n, side="right")) - 1
        return int(keys[i]) if i >= 0 else 0

    def index_of_pts(self, pts: int) -> int:
        """Frame index whose timestamp is ``pts``, or -1 if no frame has it."""
        i = int(np.searchsorted(self.pts, pts))
        return i if i < self.pts.size and self.pts[i] == pts else -1

    def gaps(self) -> np.ndarray:
        """Frames that follow a timestamp gap (likely dropped camera frames).

        Returns
        -------
        frames : (G,) int64
            Indices n where ``pts[n] - pts[n-1]`` exceeds 1.5 nominal frame periods.
        """
        if self.n_frames < 2:
            return np.zeros(0, dtype=np.int64)
        step = 1 / (self.fps * self.time_base)
        return np.flatnonzero(np.diff(self.pts) > 1.5 * float(step)) + 1

    def matches(self, path: str | Path) -> bool:
        """True when ``path`` still has the size and mtime this index was built from."""
        st = Path(path).stat()
        return st.st_size == self.file_size and st.st_mtime_ns == self.mtime_ns


def _nominal_fps(pts: np.ndarray, time_base: Fraction, fallback) -> Fraction:
    """Frame rate from the median timestamp step; ``fallback`` for < 2 frames."""
    if pts.size < 2:
        return Fraction(fallback or 0).limit_denominator(100000)
    step = int(np.median(np.diff(pts)))
    return Fraction(1) / (step * time_base)


_AV_ERRORS = (av.FFmpegError, OSError, ValueError, UnicodeDecodeError)


def build_index(path: str | Path, progress=None) -> VideoIndex:
    """Build the index of ``path`` by demuxing every packet (no decoding).

    This reads the whole file once (I/O bound: a 20-min 4K file is ~9 GB).

    Parameters
    ----------
    path : str or Path
        A video file; its first video stream is indexed.
    progress : callable(bytes_done, bytes_total), optional
        Called every 256 packets with the file position.

    Returns
    -------
    index : VideoIndex

    Raises
    ------
    FormatError
        If the file cannot be opened, has no video stream, or its packets lack
        or repeat timestamps.
    """
    path = Path(path)
    st = video_stat(path)
    check_container(path)
    try:
        container = av.open(str(path))
    except _AV_ERRORS as exc:
        raise FormatError(path, f"cannot open video: {exc}") from exc
    try:
        return _demux_index(path, container, st, progress)
    except av.FFmpegError as exc:
        raise FormatError(path, f"cannot read video: {exc}") from exc


def _demux_index(path: Path, container, st, progress) -> VideoIndex:
    """The index from an open container (see :func:`build_index`)."""
    with container:
        if not container.streams.video:
            raise FormatError(path, "no video stream")
        stream = container.streams.video[0]
        pts_list: list = []
        key_list: list = []
        for packet in container.demux(stream):
            if packet.size == 0 and packet.pts is None:
                continue  # the flush packet at the end
            if packet.pts is None:
                raise FormatError(path, f"packet {len(pts_list)} has no presentation timestamp")
            pts_list.append(packet.pts)
            key_list.append(packet.is_keyframe)
            if progress is not None and len(pts_list) % 256 == 0 and packet.pos is not None:
                progress(int(packet.pos), st.st_size)
        tb = stream.time_base
        size = (stream.codec_context.width, stream.codec_context.height)
        codec, rate = stream.codec_context.name, stream.average_rate
    pts = np.asarray(pts_list, dtype=np.int64)
    order = np.argsort(pts, kind="stable")
    pts, key = pts[order], np.asarray(key_list, dtype=bool)[order]
    if pts.size == 0:
        raise FormatError(path, "video stream has no frames")
    if np.any(np.diff(pts) == 0):
        dup = int(np.flatnonzero(np.diff(pts) == 0)[0])
        raise FormatError(path, f"two packets share the timestamp {pts[dup]} (frame {dup})")
    return VideoIndex(path, pts, key, Fraction(tb), size, _nominal_fps(pts, Fraction(tb), rate),
                      st.st_size, st.st_mtime_ns, codec)


def cache_dir() -> Path:
    """Folder for sidecars of videos in read-only folders."""
    env = os.environ.get("POP3D_CACHE_DIR")
    base = Path(env) if env else Path.home() / ".cache" / "pop3d"
    return base / "video-index"


def sidecar_path(path: str | Path, in_cache: bool = False) -> Path:
    """Where the index of ``path`` is stored (next to it, or in :func:`cache_dir`)."""
    path = Path(path).resolve()
    name = f".{path.name}.pop3d-index.npz"
    if not in_cache:
        return path.with_name(name)
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:16]
    return cache_dir() / f"{digest}{name}"


def _write_sidecar(index: VideoIndex, target: Path) -> None:
    with atomic_write(target, "wb") as fh:
        np.savez(fh, version=_VERSION, pts=index.pts, keyframe=index.keyframe,
                 time_base=np.array([index.time_base.numerator, index.time_base.denominator]),
                 fps=np.array([index.fps.numerator, index.fps.denominator]),
                 size=np.array(index.size), file_size=index.file_size,
                 mtime_ns=index.mtime_ns, codec=index.codec)


def _read_sidecar(target: Path, video: Path) -> VideoIndex | None:
    """The index stored in ``target`` if it is readable and matches ``video``."""
    try:
        with np.load(target, allow_pickle=False) as z:
            if int(z["version"]) != _VERSION:
                return None
            index = VideoIndex(video, z["pts"].astype(np.int64), z["keyframe"].astype(bool),
                               Fraction(*map(int, z["time_base"])), tuple(map(int, z["size"])),
                               Fraction(*map(int, z["fps"])), int(z["file_size"]),
                               int(z["mtime_ns"]), str(z["codec"]))
    except (OSError, KeyError, ValueError, EOFError, TypeError, ZeroDivisionError, zipfile.BadZipFile):
        return None  # damaged or foreign sidecar: rebuild the index
    return index if index.matches(video) else None


def load_index(path: str | Path, use_cache: bool = True, rebuild: bool = False,
               progress=None) -> VideoIndex:
    """The index of ``path``: from a valid sidecar, or built and then stored.

    Parameters
    ----------
    path : str or Path
        Video file.
    use_cache : bool
        Read and write sidecars; False always builds and stores nothing.
    rebuild : bool
        Ignore existing sidecars (they are replaced).
    progress : callable(bytes_done, bytes_total), optional
        Passed to :func:`build_index` when the index must be built.

    Returns
    -------
    index : VideoIndex
    """
    path = Path(path)
    video_stat(path)
    if not use_cache:
        return build_index(path, progress)
    targets = (sidecar_path(path), sidecar_path(path, in_cache=True))
    if not rebuild:
        for target in targets:
            if target.exists() and (found := _read_sidecar(target, path)) is not None:
                return found
    index = build_index(path, progress)
    for target in targets:
        try:
            _write_sidecar(index, target)
            break
        except (OSError, EnvironmentProblem):
            continue  # read-only folder or full disk: try the cache folder, else keep it in memory
    return index
