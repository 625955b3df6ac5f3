"""The dataset's ``SyncArray`` pickle from a fitted LED sync (:func:`write_sync_array`).

The file holds (video frame, mo-cap frame) pairs, both whole numbers, one per flash; the reference
pipeline interpolates between them and maps only the frames from the first pair to the last.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .ledsync import SyncResult

__all__ = ["write_sync_array", "END_REACH"]


#: frames at each end of the video an end pair may sit on (``span=True``; the best rounded of them)
END_REACH = 4


def write_sync_array(path, result: SyncResult, reach: int = 3, n_video_frames: int | None = None,
                     tolerance_ms: float = 0.6, search: int = 75, end_search: int = 30, span: bool = False):
    """Write the dataset's ``SyncArray`` pickle: (video frames, mo-cap frames), both int64.

    The file's mo-cap frames are whole numbers, so each pair is a video frame near its flash at which
    the fitted map ``a + b video`` lands within ``tolerance_ms`` of a whole mo-cap frame: the first lit
    frame of the flash or up to ``reach`` frames later (the LED is still lit) when one of those does
    (the one rounding best); otherwise the nearest frame within ``search`` frames of the flash that does
    (at 29.97 fps the rounding moves by 0.01 mo-cap frames every 3 frames, 1 ms per 30 frames); otherwise
    the one rounding best within ``search``. The first pair never lies before the first flash, the last
    never past the last flash's lit frames (``reach``) nor the video's last frame
    (``n_video_frames - 1``), and they move inwards by at most ``end_search`` frames (the reference
    pipeline maps only the frames between the first and the last pair): the file covers the flashes'
    span less those frames. With ``span=True`` the video's own end pairs (below) keep that span, so the
    flashes' end pairs search as far as the others (``search``) and round as well (an end pair held to
    30 frames rounds up to 1.3 ms at 29.97 fps, which on top of a map 1.46 ms off at the first flash
    made a pair 2.33 ms off). Each pair stays between its neighbours' flashes. ``reach=0``, ``search=0``,
    ``end_search=0``: the first lit frames (rounding up to 5 ms).

    ``span=True`` (with ``n_video_frames``) also gives each end of the video that the flashes' pairs leave
    :data:`END_REACH` frames or more out a pair on the fitted map, so that every frame of the video is
    synchronised (a reader maps only between the first and last pair; a 10 s recording whose last flash is
    cut by the video's end would otherwise lose up to a second of sync). Such a pair sits on whichever of
    the first / last :data:`END_REACH` frames rounds best, and only when that is within what a flash pair
    may round (1 / (2 (END_REACH - 1)) mo-cap frames, ~1.7 ms at 30 fps / 100 Hz).

    Returns the largest rounding of the mo-cap frames, ms (<= ``tolerance_ms`` when every flash found a
    frame within its search; <= 1.7 ms at 30 fps / 100 Hz with ``reach`` >= 2; at 29.97 fps about 1.3 ms
    at most for a flash's end pair without ``span``, and up to 1.7 ms for the video's end pairs).
    """
    from pop3d.pickles import dump_pickle

    flashes = result.sync.video_frames.astype(np.int64)
    last = flashes.size - 1
    if span and n_video_frames is not None:
        end_search = max(end_search, search)  # the video's end pairs keep the span: the flashes' may move in
    cap = np.inf if n_video_frames is None else n_video_frames - 1
    tol = tolerance_ms * 1e-3 * result.rate
    video = np.empty_like(flashes)
    for i, v in enumerate(flashes):
        lo = v if i == 0 else max(v - (end_search if i == last else search), (flashes[i - 1] + v) // 2 + 1,
                                  video[i - 1] + 1)
        hi = v + reach if i == last else min(v + max(end_search if i == 0 else search, reach),
                                             (v + flashes[i + 1]) // 2)
        video[i] = _pair_frame(result, int(v), int(lo), int(min(hi, cap)), reach, tol)
    if span and n_video_frames is not None:
        video = _with_end_pairs(result, video, int(n_video_frames))
    exact = result.a + result.b * video
    mocap = np.rint(exact).astype(np.int64)
    dump_pickle((video, mocap), path)
    return float(np.max(np.abs(mocap - exact)) / result.rate * 1e3)


def _with_end_pairs(result: SyncResult, video: np.ndarray, n_video_frames: int) -> np.ndarray:
    """``video`` (the pairs' video frames, ascending) with the end pairs of ``span=True`` added."""
    ends = []
    if video[0] >= END_REACH:
        ends.append(np.arange(END_REACH))
    if video[-1] < n_video_frames - END_REACH:
        ends.append(np.arange(n_video_frames - END_REACH, n_video_frames))
    added = []
    for cand in ends:
        exact = result.a + result.b * cand.astype(np.float64)
        off = np.abs(exact - np.rint(exact))
        k = int(np.argmin(off))
        if off[k] <= 1.0 / (2 * (END_REACH - 1)):
            added.append(int(cand[k]))
    return np.unique(np.concatenate([video, np.asarray(added, np.int64)]))


def _pair_frame(result: SyncResult, flash: int, lo: int, hi: int, reach: int, tol: float) -> int:
    """The video frame in ``[lo, hi]`` for the SyncArray pair of the flash whose first lit frame is
    ``flash`` (see :func:`write_sync_array`; ``tol`` in mo-cap frames)."""
    if hi < lo:  # the flash's own frame lies past the video's end: keep it as close as the video allows
        return max(min(flash, hi), 0)
    frames = np.arange(max(lo, 0), hi + 1)
    exact = result.a + result.b * frames
    off = np.abs(exact - np.rint(exact))
    lit = (frames >= flash) & (frames <= flash + reach)
    if lit.any() and off[lit].min() <= tol:
        return int(frames[lit][np.argmin(off[lit])])
    good = off <= tol
    if good.any():
        dist = np.abs(frames - flash) + 0.5 * (frames < flash)  # ties: the later frame (the LED lit)
        return int(frames[good][np.argmin(dist[good])])
    return int(frames[np.argmin(off)])
