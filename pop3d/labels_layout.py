"""Place ID labels next to their boxes so that no label covers another label or crosses a box line.

Used by the video views for the bird IDs (in screen pixels, since labels keep
their size when the view zooms), GUI-free and tested on random scenes.

Rules, for every label: its rectangle never intersects another label's, and
never touches the outline of any box (its own included); it may lie inside a
box only when nothing outside is free nearby. Candidates are tried in order of
preference (above the box, left then right aligned; below; beside; inside the
top-left corner; then further out, step by step); the last resort is above
everything placed so far, which is always free.
"""

from __future__ import annotations

import numpy as np

__all__ = ["place_labels", "rects_overlap", "crosses_outline"]


def rects_overlap(a, b, margin: float = 0.0) -> np.ndarray:
    """Whether rectangles intersect (closed), after growing ``a`` by ``margin``.

    Parameters
    ----------
    a : (..., 4) float, (x, y, w, h) px
    b : (..., 4) float, (x, y, w, h) px (broadcast against ``a``)

    Returns
    -------
    (...) bool
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    return ((a[..., 0] - margin <= b[..., 0] + b[..., 2]) & (b[..., 0] <= a[..., 0] + a[..., 2] + margin)
            & (a[..., 1] - margin <= b[..., 1] + b[..., 3]) & (b[..., 1] <= a[..., 1] + a[..., 3] + margin))


def crosses_outline(rect, box, margin: float = 0.0) -> np.ndarray:
    """Whether ``rect`` (grown by ``margin``) touches the outline of ``box``: it meets the box
    without lying strictly inside it.

    Parameters
    ----------
    rect, box : (..., 4) float, (x, y, w, h) px (broadcast)

    Returns
    -------
    (...) bool
    """
    r, b = np.asarray(rect, float), np.asarray(box, float)
    inside = ((r[..., 0] - margin > b[..., 0]) & (r[..., 1] - margin > b[..., 1])
              & (r[..., 0] + r[..., 2] + margin < b[..., 0] + b[..., 2])
              & (r[..., 1] + r[..., 3] + margin < b[..., 1] + b[..., 3]))
    return rects_overlap(r, b, margin) & ~inside


def _candidates(box, size, gap: float, rings: int, first: int = 0) -> np.ndarray:
    """(M, 2) top-left corners to try for a label of ``size`` at ``box``, best first: the 7 next to the
    box (``rings == 0``), or those of rings ``first`` .. ``rings`` further out."""
    x, y, w, h = box
    lw, lh = size
    gap = gap + 0.5  # the checks count a rectangle exactly ``gap`` away as touching
    above, below = y - lh - gap, y + h + gap
    left, right = x, x + w - lw
    out = [(left, above), (right, above), (left, below), (right, below),
           (x - lw - gap, y), (x + w + gap, y), (x + gap, y + gap)] if first == 0 else []
    for k in range(max(first, 1), rings + 1):
        dy, dx = k * (lh + gap), k * (lw + gap) / 2
        out += [(left, above - dy), (right, above - dy), (left, below + dy), (right, below + dy),
                (x - lw - gap - dx, y), (x + w + gap + dx, y),
                (x - lw - gap, y + dy), (x + w + gap, y + dy)]
    return np.asarray(out, float)


def place_labels(boxes, sizes, gap: float = 2.0, bounds=None, order=None, rings: int = 6) -> np.ndarray:
    """Top-left corners of one label per box.

    Parameters
    ----------
    boxes : (N, 4) float, (x, y, w, h) screen px, y down; a row with NaN has no label
    sizes : (N, 2) float, (w, h) px of each label
    gap : float
        Clearance kept from box lines and other labels, px.
    bounds : (x0, y0, x1, y1) float, optional
        Preferred area (the widget): among candidates outside other boxes (then among the
        others), those inside it come first.
    order : (N,) int, optional
        Placement order (first placed gets its preferred spot); default: boxes top to bottom.
    rings : int
        How many steps outward are tried before the last resort.

    Returns
    -------
    (N, 2) float64, px; NaN where the box is NaN. With ``r = (x, y, w, h)`` of the label,
    ``rects_overlap(r_i, r_j, gap) is False`` for i != j and ``crosses_outline(r_i, box_j, gap)``
    is False for every box j.
    """
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    sizes = np.asarray(sizes, float).reshape(-1, 2)
    out = np.full((len(boxes), 2), np.nan)
    live = np.flatnonzero(np.isfinite(boxes).all(1) & np.isfinite(sizes).all(1))
    if order is None:
        order = live[np.argsort(boxes[live, 1], kind="stable")]
    obstacles = boxes[live]
    placed: list[np.ndarray] = []
    usable = set(live.tolist())
    for i in (int(i) for i in order if int(i) in usable):
        for first, last in ((0, 0), (1, rings)):  # next to the box first: most labels end there, cheaply
            cand = _candidates(boxes[i], sizes[i], gap, last, first)
            rects = np.concatenate([cand, np.broadcast_to(sizes[i], cand.shape)], 1)  # (M, 4)
            ok = ~crosses_outline(rects[:, None], obstacles[None], gap).any(1)
            if placed:
                ok &= ~rects_overlap(rects[:, None], np.array(placed)[None], gap).any(1)
            out[i] = _best(rects, ok, obstacles, boxes[i], bounds, strict=first == 0)
            if np.isfinite(out[i]).all():
                break
        if not np.isfinite(out[i]).all():
            out[i] = _above_everything(boxes[i], sizes[i], obstacles, placed, gap)
        placed.append(np.r_[out[i], sizes[i]])
    return out


def _best(rects, ok, obstacles, own, bounds, strict: bool = False) -> np.ndarray:
    """The first acceptable candidate: outside other boxes first, then in ``bounds`` first.

    ``strict``: only a candidate outside other boxes and in ``bounds`` will do (the first, near ring:
    anything less waits for the rings further out)."""
    inside_other = (rects_overlap(rects[:, None], obstacles[None]) & ~np.all(obstacles[None] == own, -1)).any(1)
    tiers = [ok & ~inside_other, ok]
    if bounds is not None:
        x0, y0, x1, y1 = bounds
        inb = (rects[:, 0] >= x0) & (rects[:, 1] >= y0) & (rects[:, 0] + rects[:, 2] <= x1) \
            & (rects[:, 1] + rects[:, 3] <= y1)
        tiers = [tiers[0] & inb, tiers[0], tiers[1] & inb, tiers[1]]
    if strict:
        tiers = tiers[:1]
    for t in tiers:
        idx = np.flatnonzero(t)
        if len(idx):
            return rects[idx[0], :2].copy()
    return np.full(2, np.nan)


def _above_everything(box, size, obstacles, placed, gap: float) -> np.ndarray:
    """A spot above every box and label so far: free by construction."""
    tops = [obstacles[:, 1].min()] + [p[1] for p in placed]
    return np.array([box[0], min(tops) - size[1] - 2 * gap - 1.0])
