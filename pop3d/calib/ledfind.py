"""Find the flashing LED in a video (``--led-box auto`` / ``pop3d sync --box auto``).

The image is read in blocks; the LED's blocks rise on the flash period and stay
lit as long as a flash lasts, a bird walking by does not (see :func:`find_led_box`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pop3d.errors import Pop3dError
from pop3d.video.probe import iter_frames, probe_video

__all__ = ["LedBox", "find_led_box", "led_in_box"]


@dataclass
class LedBox:
    """Where :func:`find_led_box` found the LED.

    Attributes
    ----------
    box : (x, y, w, h) int, px.
    signal : (F,) float64, max pixel value inside the box per frame (as :func:`video_flash_signal`).
    onsets : (K,) float64, video frames of the flashes that make the periodic chain.
    n_blocks : int, image blocks that flash with that chain.
    edge_signal : (F,) float64, the value of the box's block with the largest flash contrast (max over
        RGB and the block's pixels): on the LED itself, so it rises in proportion to the lit share of
        the exposure, where the box's maximum does not while a bright background pixel in the box
        is the brightest (see :func:`pop3d.calib.flashedges.video_edges`).
    """

    box: tuple
    signal: np.ndarray
    onsets: np.ndarray
    n_blocks: int
    edge_signal: np.ndarray | None = None


def _read_small(path, step: int, progress=None):
    """(F, h, w) uint8 max over RGB and over ``step`` x ``step`` blocks of every frame; (W, H)."""
    size = probe_video(path).size
    frames = []
    for _, image in iter_frames(path, "rgb24", threads=True):
        img = image.max(axis=2)
        h, w = -(-img.shape[0] // step) * step, -(-img.shape[1] // step) * step
        img = np.pad(img, ((0, h - img.shape[0]), (0, w - img.shape[1])))
        frames.append(img.reshape(h // step, step, w // step, step).max(axis=(1, 3)))
        if progress is not None:
            progress.update(1)
    if len(frames) < 3:
        raise Pop3dError(f"{path}: only {len(frames)} frame(s)")
    return np.stack(frames), size


def _chain(rises, period: float, tol: float = 1.6):
    """Largest subset of rise frames on one grid of ``period`` (within ``tol`` frames)."""
    best = rises[:1]
    for t0 in rises:
        k = (rises - t0) / period
        on = np.abs(k - np.rint(k)) * period < tol
        if on.sum() > best.size:
            best = rises[on]
    return best


def find_led_box(path, threshold: float = 30.0, period_frames: float | None = None,
                 lit_frames: float | None = None, step: int = 4, progress=None) -> LedBox:
    """Find the flashing LED in a video (``--led-box auto``).

    The image is cut into ``step`` x ``step`` blocks (max over RGB and the
    block). A block flashes where its value rises by more than ``threshold``
    from one frame to the next. The LED's blocks rise on a grid of the flash
    period (``period_frames``, e.g. the mo-cap's period at the nominal rates;
    default: each block's median interval) and stay lit about ``lit_frames``
    frames; a bird walking by rises at irregular times and stays in a block for
    another length of time. The best block's rise frames (the longest periodic
    chain, fewest rises off it, lit for the expected time) pick the LED; the box
    holds every block connected to it that rises on the same frames, plus one
    block around.

    Returns
    -------
    LedBox (its ``signal`` spares a second reading of the video).

    Raises
    ------
    Pop3dError
        Nothing in the image flashes at least twice on a periodic grid.
    """
    import cv2

    small, size = _read_small(path, step, progress)
    F = small.shape[0]
    s = small.astype(np.int16)
    rise = np.diff(s, axis=0) > threshold  # (F-1, h, w): rise into frame t+1
    n_rise = rise.sum(0)
    max_rises = F // 5 if period_frames is None else int(2 * F / period_frames) + 4
    ys, xs = np.nonzero((n_rise >= 2) & (n_rise <= max_rises))
    base = np.percentile(small, 10, axis=0)
    best, scores = None, {}
    for y, x in zip(ys, xs):
        lit = small[:, y, x] - base[y, x] > threshold
        r = np.flatnonzero(rise[:, y, x]) + 1.0
        if lit[0]:  # lit from the first frame: a flash began before the video (counts on the grid)
            r = np.concatenate([[0.0], r])
        p = period_frames or float(np.median(np.diff(r)))
        if p < 10:  # an LED flashes every second or so, not every few frames
            continue
        ch = _chain(r, p)
        if ch.size < 2:
            continue
        runs = np.array([np.argmin(np.append(lit[int(t):], False)) for t in ch])  # lit frames after each rise
        cut = (ch + runs >= F) | (ch == 0)  # flash cut by the end or the start of the video
        want = lit_frames or float(np.median(runs[~cut] if (~cut).any() else runs))
        near = np.abs(runs - want) <= max(1.5, 0.25 * want)
        steady = float(np.mean(near | (cut & (runs <= want + max(1.5, 0.25 * want)))))
        score = ch.size * steady - 0.5 * (r.size - ch.size)
        scores[(y, x)] = (score, ch)
        if best is None or score > best[0]:
            best = (score, y, x, ch)
    if best is None or best[0] < 1.5:
        raise Pop3dError(f"{path}: found no LED (nothing in the image flashes at least twice on a periodic "
                         "grid); give --led-box x,y,w,h")

    def sharing(ch):  # blocks that flash on the same frames
        m = np.zeros(n_rise.shape, np.uint8)
        for (y, x), (_, c) in scores.items():
            if c.size == ch.size and np.all(np.abs(c - ch) <= 1):
                m[y, x] = 1
        return m

    # among the best-scoring blocks, the LED is the one whose flashes most blocks share (its glow)
    top = sorted(((sc, yx) for yx, (sc, _) in scores.items() if sc >= best[0] - 0.5), reverse=True)[:20]
    picked = max(top, key=lambda t: sharing(scores[t[1]][1]).sum())
    (by, bx), ch = picked[1], scores[picked[1]][1]
    same = sharing(ch)
    _, lab = cv2.connectedComponents(same, connectivity=8)
    yy, xx = np.nonzero(lab == lab[by, bx])
    y0, y1 = max(yy.min() - 1, 0), min(yy.max() + 2, n_rise.shape[0])
    x0, x1 = max(xx.min() - 1, 0), min(xx.max() + 2, n_rise.shape[1])
    return _box_signals(small, (y0, y1, x0, x1), step, size, ch[ch > 0] - 0.5, int(yy.size))


def _box_signals(small, blocks, step: int, size, onsets, n_blocks: int) -> LedBox:
    """The LedBox of the blocks ``(y0, y1, x0, x1)`` of ``small``: the box's maximum and its best block."""
    y0, y1, x0, x1 = blocks
    sub = small[:, y0:y1, x0:x1]
    signal = sub.max(axis=(1, 2)).astype(np.float64)
    contrast = sub.max(axis=0).astype(np.float64) - np.median(sub, axis=0)
    iy, ix = np.unravel_index(int(np.argmax(contrast)), contrast.shape)
    box = (int(x0 * step), int(y0 * step), int(min(x1 * step, size[0]) - x0 * step),
           int(min(y1 * step, size[1]) - y0 * step))
    return LedBox(box, signal, onsets, n_blocks, sub[:, iy, ix].astype(np.float64))


def led_in_box(path, box, step: int = 4, progress=None) -> LedBox:
    """The LED signals of a given box ``(x, y, w, h)`` px (``--led-box x,y,w,h``), as
    :func:`find_led_box` gives them for the box it finds: the box's maximum per frame and the value of
    its block with the largest flash contrast (``edge_signal``, the one the edges are timed on). The box
    is widened to whole ``step`` x ``step`` blocks; a box the finder found gives the same signals.

    Raises
    ------
    Pop3dError
        The box lies outside the image.
    """
    small, size = _read_small(path, step, progress)
    x, y, w, h = (int(v) for v in box)
    x0, y0 = max(x // step, 0), max(y // step, 0)
    x1, y1 = min(-(-(x + w) // step), small.shape[2]), min(-(-(y + h) // step), small.shape[1])
    if x1 <= x0 or y1 <= y0:
        raise Pop3dError(f"{path}: LED box {tuple(box)} lies outside the {size[0]}x{size[1]} image")
    return _box_signals(small, (y0, y1, x0, x1), step, size, np.empty(0), (y1 - y0) * (x1 - x0))
