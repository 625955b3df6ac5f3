"""Test videos that carry their own frame number, and a reader for it.

Every frame of a video made by :func:`write_test_video` shows its display-order
index twice: as a machine-readable barcode across the top of the image and as a
big digit string for humans. :func:`read_barcode` recovers the number from a
decoded frame at any resolution (originals and proxies alike), so a test can
check that "frame n" really is the n-th frame.

The files are H.264 (PyAV's bundled libx264) with B-frames, a fixed GOP, a
29.97 fps clock, an optional non-zero start time and optional timestamp gaps
(dropped camera frames), which are the properties of real camera files that
break naive readers.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

__all__ = ["write_test_video", "read_barcode", "BARCODE_BITS"]

#: Number of data bits in the barcode (frame numbers up to 2**20 - 1).
BARCODE_BITS = 20
# Cell layout: white, black guard; BARCODE_BITS data bits (MSB first); even parity; white guard.
_N_CELLS = BARCODE_BITS + 4
_BAND = 0.12  # barcode band height as a fraction of the image height


def _barcode_cells(n: int) -> np.ndarray:
    """Cell values (0/1) of the barcode for frame ``n``; (_N_CELLS,) uint8."""
    bits = (n >> np.arange(BARCODE_BITS - 1, -1, -1)) & 1
    parity = int(bits.sum()) & 1
    return np.concatenate([[1, 0], bits, [parity, 1]]).astype(np.uint8)


def _cell_edges(width: int) -> np.ndarray:
    """Pixel column edges of the barcode cells; (_N_CELLS + 1,) int."""
    return np.round(np.linspace(0, width, _N_CELLS + 1)).astype(int)


def _background(n: int, size: tuple[int, int], noise: int = 0) -> np.ndarray:
    """A moving colour pattern so that consecutive frames differ; (H, W, 3) uint8.

    ``noise`` > 0 adds temporal noise of that amplitude (grey levels), which
    raises the bitrate towards that of real camera files (for benchmarks).
    """
    w, h = size
    x = np.arange(w, dtype=np.float32)[None, :]
    y = np.arange(h, dtype=np.float32)[:, None]
    phase = 0.15 * n
    img = np.empty((h, w, 3), np.uint8)
    img[..., 0] = 127 + 100 * np.sin(x / 23.0 + phase)
    img[..., 1] = 127 + 100 * np.sin(y / 17.0 - 0.7 * phase)
    a, b = x / 31.0 + 1.3 * phase, y / 31.0  # sin(a + b), separably
    img[..., 2] = 127 + 100 * (np.sin(a) * np.cos(b) + np.cos(a) * np.sin(b))
    if noise:
        rng = np.random.default_rng(n)
        tile = rng.integers(0, 2 * noise + 1, (min(h, 256), min(w, 256), 1), dtype=np.uint8)
        reps = (-(-h // tile.shape[0]), -(-w // tile.shape[1]), 3)
        img = np.clip(img.astype(np.int16) + np.tile(tile, reps)[:h, :w] - noise, 0, 255)
        img = img.astype(np.uint8)
    return img


def render_test_frame(n: int, size: tuple[int, int], noise: int = 0) -> np.ndarray:
    """Render the image of test frame ``n``.

    Parameters
    ----------
    n : int
        Frame number to draw (0 <= n < 2**BARCODE_BITS).
    size : (W, H) int
        Image size in px.
    noise : int
        Amplitude of added temporal noise in grey levels (0: none).

    Returns
    -------
    image : (H, W, 3) uint8, RGB
    """
    if not 0 <= n < 2**BARCODE_BITS:
        raise ValueError(f"frame number {n} does not fit in {BARCODE_BITS} bits")
    w, h = size
    img = _background(n, size, noise)
    band = max(4, int(round(_BAND * h)))
    edges = _cell_edges(w)
    for value, x0, x1 in zip(_barcode_cells(n), edges[:-1], edges[1:]):
        img[:band, x0:x1] = 255 if value else 0
    text = str(n)
    scale = h / 120.0
    thick = max(1, int(h / 60))
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    org = (max(0, (w - tw) // 2), band + (h - band + th) // 2)
    cv2.rectangle(img, (org[0] - 4, org[1] - th - 4), (org[0] + tw + 4, org[1] + 8), (0, 0, 0), -1)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick,
                cv2.LINE_AA)
    return img


def read_barcode(image: np.ndarray) -> int:
    """Read the frame number from an image of a test video.

    Works on any resolution and on RGB, BGR or grey images, since only
    brightness is used. Each cell is sampled in its central half.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) uint8
        A decoded frame (original or scaled).

    Returns
    -------
    n : int
        The frame number drawn into the image.

    Raises
    ------
    ValueError
        If the guard cells or the parity bit do not match (not a test frame,
        or a corrupted one).
    """
    img = np.asarray(image)
    h, w = img.shape[:2]
    band = max(4, int(round(_BAND * h)))
    y0, y1 = band // 4, max(band // 4 + 1, (3 * band) // 4)
    rows = img[y0:y1:max(1, (y1 - y0) // 4)].astype(np.float64)  # a few rows suffice
    grey = rows.mean(axis=2) if rows.ndim == 3 else rows
    edges = _cell_edges(w)
    values = []
    for x0, x1 in zip(edges[:-1], edges[1:]):
        q = (x1 - x0) // 4
        cell = grey[:, x0 + q : max(x0 + q + 1, x1 - q)]
        values.append(1 if cell.mean() > 127.5 else 0)
    cells = np.array(values)
    bits = cells[2 : 2 + BARCODE_BITS]
    if cells[0] != 1 or cells[1] != 0 or cells[-1] != 1 or (int(bits.sum()) & 1) != cells[-2]:
        raise ValueError(f"no valid barcode in this image (cells {cells.tolist()})")
    return int((bits * (1 << np.arange(BARCODE_BITS - 1, -1, -1))).sum())


def _frame_pts(n_frames: int, step: int, offset: int, drops: tuple[int, ...]) -> np.ndarray:
    """Presentation timestamps of the kept frames; (F,) int64, stream ticks.

    A dropped camera frame before kept frame d leaves a gap of one extra step.
    """
    shift = np.zeros(n_frames, dtype=np.int64)
    for d in drops:
        if not 0 < d < n_frames:
            raise ValueError(f"drop position {d} must be in 1..{n_frames - 1}")
        shift[d:] += 1
    return offset + (np.arange(n_frames, dtype=np.int64) + shift) * step


def write_test_video(
    path: str | Path,
    n_frames: int,
    size: tuple[int, int] = (320, 240),
    fps: Fraction | float = Fraction(30000, 1001),
    b_frames: bool = True,
    start_time: float = 0.0,
    gop: int = 12,
    drops: tuple[int, ...] = (),
    crf: int = 18,
    preset: str = "veryfast",
    open_gop: bool = False,
    noise: int = 0,
) -> Path:
    """Write an H.264 mp4 whose frame n shows the number n.

    Parameters
    ----------
    path : str or Path
        Output file (``.mp4``).
    n_frames : int
        Number of frames F written (indices 0..F-1 in display order).
    size : (W, H) int
        Frame size in px; both even.
    fps : Fraction or float
        Nominal frame rate in Hz (default 30000/1001 = 29.97).
    b_frames : bool
        Use 2 B-frames (real camera files have them; frames then arrive in
        decode order, not display order).
    start_time : float
        Presentation time of frame 0 in s (real files may start at t != 0).
    gop : int
        Keyframe interval in frames (fixed, no scene-cut keyframes).
    drops : tuple of int
        Kept-frame indices d before which one camera frame was dropped: the
        timestamps jump by two frame periods between frames d-1 and d.
    crf : int
        libx264 constant rate factor.
    preset : str
        libx264 preset.
    open_gop : bool
        Let B-frames that precede a keyframe in display order reference the
        previous GOP (seeking to that keyframe cannot decode them).
    noise : int
        Temporal noise amplitude (grey levels); > 0 gives realistic bitrates.

    Returns
    -------
    path : Path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fps = Fraction(fps).limit_denominator(100000)
    w, h = size
    if w % 2 or h % 2:
        raise ValueError(f"size {size} must be even in both dimensions")
    # Clock with an integer number of ticks per frame (1001 at 1/30000 s for 29.97 fps).
    time_base = Fraction(1, fps.numerator)
    step = fps.denominator
    pts = _frame_pts(n_frames, step, int(round(start_time / time_base)), tuple(drops))
    with av.open(str(path), "w", format="mp4") as out:
        stream = out.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.time_base = time_base
        stream.codec_context.time_base = time_base
        bf = 2 if b_frames else 0
        stream.options = {
            "crf": str(crf),
            "preset": preset,
            "x264-params": f"keyint={gop}:min-keyint={gop}:scenecut=0:bframes={bf}"
            + (":open-gop=1" if open_gop else ""),
        }
        for n in range(n_frames):
            frame = av.VideoFrame.from_ndarray(render_test_frame(n, size, noise), format="rgb24")
            frame = frame.reformat(format="yuv420p")
            frame.pts, frame.time_base = int(pts[n]), time_base
            out.mux(stream.encode(frame))
        out.mux(stream.encode(None))
    return path
