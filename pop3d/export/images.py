"""Frame-exact, parallel, resumable image extraction.

Each video is decoded once, in frame order, by :class:`pop3d.video.reader.VideoReader`
(exact n-th frame by presentation timestamp; forward reads continue the running
decoder and long jumps seek to the keyframe before the target). Videos are
processed in parallel by threads (PyAV and OpenCV release the GIL).

Resuming: every image is written atomically (temp file + rename), then a line
``<key> <relative path>`` is appended to ``<out>/.pop3d-export/done.txt``; the key
hashes what the image is (video, frame, crop, size, format). A rerun skips an
image only when the journal has its key *and* the file exists, so a half-written
or stale image is never taken as done.
"""

from __future__ import annotations

import hashlib
import os
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..atomic import write_bytes
from ..errors import Pop3dError
from ..names import inside_root

__all__ = ["ImageSettings", "extract_images", "render_crop", "prune_images", "JOURNAL"]

JOURNAL = Path(".pop3d-export") / "done.txt"


@dataclass(frozen=True)
class ImageSettings:
    """Image output settings.

    Attributes
    ----------
    format : {"jpg", "png", ""}
        ``""`` = the format's default (PNG for DeepLabCut, JPEG otherwise).
    quality : int
        JPEG quality 1-100.
    jobs : int
        Videos decoded at once.
    pad : {"constant", "replicate"}
        How crops reaching past the frame edge are filled.
    """

    format: str = ""
    quality: int = 95
    jobs: int = 2
    pad: str = "constant"


def render_crop(image, window, pad: str = "constant") -> np.ndarray:
    """Cut and scale a crop window out of a frame.

    Parameters
    ----------
    image : (H, W, 3) uint8
    window : CropWindow or None (None returns the image).

    Returns
    -------
    (out, out, 3) uint8
    """
    if window is None:
        return image
    h, w = image.shape[:2]
    x0, y0, s = window.x0, window.y0, window.side
    sx0, sy0 = max(x0, 0), max(y0, 0)
    sx1, sy1 = min(x0 + s, w), min(y0 + s, h)
    if sx1 <= sx0 or sy1 <= sy0:
        patch = np.zeros((s, s) + image.shape[2:], dtype=image.dtype)
    else:
        border = cv2.BORDER_REPLICATE if pad == "replicate" else cv2.BORDER_CONSTANT
        patch = cv2.copyMakeBorder(image[sy0:sy1, sx0:sx1], sy0 - y0, y0 + s - sy1,
                                   sx0 - x0, x0 + s - sx1, border, value=0)
    if window.out == s:
        return patch
    interp = cv2.INTER_AREA if window.out < s else cv2.INTER_LINEAR
    return cv2.resize(patch, (window.out, window.out), interpolation=interp)


def _key(video, frame: int, window, settings: ImageSettings) -> str:
    """Identity of an image's content, for the journal."""
    text = f"{Path(video).resolve()}|{frame}|{window.as_list() if window else None}|" \
           f"{settings.format}|{settings.quality}|{settings.pad}"
    return hashlib.sha1(text.encode()).hexdigest()[:16]


class _Journal:
    """Append-only record of finished images (thread-safe)."""

    def __init__(self, out: Path):
        self.path = out / JOURNAL
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.done: set[tuple[str, str]] = set()
        if self.path.exists():
            for line in self.path.read_text(encoding="utf-8").splitlines():
                parts = line.split(" ", 1)
                if len(parts) == 2:
                    self.done.add((parts[0], parts[1]))
        self._lock = threading.Lock()
        self._fh = self.path.open("a", encoding="utf-8")

    def is_done(self, key: str, rel: str, out: Path) -> bool:
        return (key, rel) in self.done and (out / rel).exists()

    def add(self, key: str, rel: str) -> None:
        with self._lock:
            self._fh.write(f"{key} {rel}\n")
            self._fh.flush()
            self.done.add((key, rel))

    def close(self) -> None:
        self._fh.close()


def prune_images(out, keep) -> int:
    """Delete images an earlier export in ``out`` wrote that the current one does not name.

    Only files recorded in the journal are touched (never anything pop3d did not write).
    Stale images would otherwise be picked up as unlabelled (background) images by
    trainers that list a folder (YOLO). Returns the number of files deleted.
    """
    out = Path(out)
    path = out / JOURNAL
    if not path.exists():
        return 0
    keep = set(keep)
    lines = path.read_text(encoding="utf-8").splitlines()
    kept, removed = [], 0
    for line in lines:
        parts = line.split(" ", 1)
        if len(parts) != 2:
            continue
        if parts[1] in keep:
            kept.append(line)
            continue
        try:
            target = inside_root(out, parts[1])      # a tampered journal deletes nothing outside
        except Pop3dError:
            continue
        if target.is_file():
            target.unlink()
            removed += 1
    write_bytes(path, ("\n".join(kept) + "\n" if kept else "").encode())
    return removed


def extract_images(records, sources, out, settings: ImageSettings | None = None,
                   progress=None, on_image=None) -> dict:
    """Write the image of every record (``record.file_name`` below ``out``).

    Parameters
    ----------
    records : list of ImageRecord
    sources : list of ExportSource (gives the video of each camera).
    out : Path, the export folder.
    settings : ImageSettings
    progress : tqdm-like object with ``update(n)``, optional.
    on_image : callable(record), optional
        Called after each image is written (tests use it to interrupt).

    Returns
    -------
    dict: ``written``, ``skipped`` (already done), ``videos``.
    """
    settings = settings or ImageSettings()
    if not settings.format:
        from dataclasses import replace
        settings = replace(settings, format="jpg")
    out = Path(out)
    groups: dict[tuple[int, int], list] = {}
    for rec in records:
        groups.setdefault((rec.source, rec.camera_index), []).append(rec)
    journal = _Journal(out)
    counts = {"written": 0, "skipped": 0, "videos": len(groups)}
    lock = threading.Lock()
    stop = threading.Event()          # set when any worker fails or the user interrupts

    def run(item):
        (si, c), recs = item
        try:
            video = _video_path(sources[si], c)
            w, s = _extract_video(video, recs, out, settings, journal, progress, on_image, stop,
                                  threads)
        except BaseException:
            stop.set()
            raise
        with lock:
            counts["written"] += w
            counts["skipped"] += s

    jobs = max(1, min(int(settings.jobs), len(groups) or 1))
    threads = "auto" if jobs == 1 else max(1, (os.cpu_count() or 2) // jobs)
    try:
        if jobs == 1:
            for item in groups.items():
                run(item)
        else:
            with ThreadPoolExecutor(jobs) as pool:
                futures = [pool.submit(run, item) for item in groups.items()]
                try:
                    for f in as_completed(futures):
                        f.result()
                except BaseException:
                    stop.set()
                    raise
    finally:
        journal.close()
    return counts


def _video_path(src, c) -> Path:
    """The video of camera ``c``, or a clear error."""
    paths = src.video_paths or []
    p = paths[c] if c < len(paths) else None
    if p is None or not Path(p).exists():
        raise Pop3dError(f"{src.name}: no video for {src.camera_names[c]} "
                         f"({p if p else 'not found'}); use --no-images to export labels only")
    return Path(p)


def _extract_video(video, recs, out, settings, journal, progress, on_image, stop, threads):
    """Decode one video in frame order and write its images; returns (written, skipped)."""
    from ..video.reader import VideoReader, convert_frame

    todo, skipped = [], 0
    for rec in recs:
        key = _key(video, rec.frame, rec.window, settings)
        if journal.is_done(key, rec.file_name, out):
            skipped += 1
        else:
            todo.append((rec, key))
    if progress is not None and skipped:
        progress.update(skipped)
    if not todo:
        return 0, skipped
    todo.sort(key=lambda t: t[0].frame)
    params = ([cv2.IMWRITE_JPEG_QUALITY, int(settings.quality)] if settings.format == "jpg"
              else [cv2.IMWRITE_PNG_COMPRESSION, 1])
    written = 0
    with VideoReader(video, threads=threads) as reader:
        current, image = None, None
        for rec, key in todo:
            if stop.is_set():
                break
            if rec.frame != current:
                image = convert_frame(reader.frame(rec.frame), format="bgr24")
                current = rec.frame
            crop = render_crop(image, rec.window, settings.pad)
            ok, buf = cv2.imencode("." + settings.format, crop, params)
            if not ok:
                raise Pop3dError(f"cannot encode {rec.file_name}")
            write_bytes(inside_root(out, rec.file_name), buf.tobytes())
            journal.add(key, rec.file_name)
            written += 1
            if progress is not None:
                progress.update(1)
            if on_image is not None:
                on_image(rec)
    return written, skipped
