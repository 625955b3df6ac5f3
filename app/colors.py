"""Colours used by every view: bird identities, lanes, flags, and the keypoint palette rule.

A bird has one identity colour everywhere (video overlays, 3D panel, timeline).
Colours are (r, g, b) ints 0-255; :func:`as_float` converts for VTK.
Keypoints are drawn in the plan's colours moved, where needed, to at least
:data:`MIN_DELTA_E` (CIEDE2000, :func:`pop3d.color_difference.delta_e2000_lab`) from every identity colour
(:func:`keypoint_colors`), so a keypoint never reads as another bird's.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from pop3d.color_difference import delta_e2000_lab as delta_e2000
from pop3d.color_difference import srgb_to_lab

__all__ = ["IDENTITY", "bird_color", "as_float", "LANE_COLORS",
           "FLAG_COLOR", "BACKGROUND", "FLOOR", "MIN_DELTA_E",
           "keypoint_colors", "next_keypoint_colour"]

#: Distinct, saturated identity colours (ten, then repeated); tab10 without grey.
IDENTITY = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (255, 215, 0),
)

#: Lane colours by kind (flags use the bird's colour).
LANE_COLORS = {
    "gaps": (150, 150, 150),
    "annotated": (80, 220, 120),
    "verdicts": (250, 250, 250),
}

#: Error glyphs and flag markers.
FLAG_COLOR = (255, 40, 40)
#: 3D panel background and floor.
BACKGROUND = (28, 30, 34)
FLOOR = (70, 74, 80)


def bird_color(index: int) -> tuple[int, int, int]:
    """Identity colour of bird ``index`` (cycles after ten birds)."""
    return IDENTITY[int(index) % len(IDENTITY)]


def as_float(rgb) -> tuple[float, float, float]:
    """(r, g, b) ints 0-255 -> floats 0-1 (VTK)."""
    return tuple(c / 255.0 for c in rgb[:3])


# ----------------------------------------------------------- colour difference
#: keypoint colours drawn in the video views are at least this far (CIEDE2000) from every identity colour
MIN_DELTA_E = 20.0


def keypoint_colors(plan_rgb, identity=IDENTITY, min_delta: float = MIN_DELTA_E) -> list[tuple[int, int, int]]:
    """Colours to draw keypoints in: the plan's, moved where they clash with an identity colour.

    A plan colour closer than ``min_delta`` (CIEDE2000) to any identity colour is
    replaced by the nearest colour (CIEDE2000 to the plan colour) of an RGB grid
    that is at least ``min_delta`` from every identity colour and, when possible,
    at least 10 from the keypoint colours already chosen.

    Parameters
    ----------
    plan_rgb : (K, 3) ints 0-255, the species plan's keypoint colours, annotation order
    identity : (N, 3) ints 0-255

    Returns
    -------
    list of K (r, g, b) ints
    """
    plan = np.asarray(plan_rgb, np.float64).reshape(-1, 3)
    id_lab = srgb_to_lab(np.asarray(identity, np.float64))
    cand = _safe_grid(tuple(map(tuple, np.asarray(identity, int))), float(min_delta))
    cand_lab = srgb_to_lab(cand)
    out: list[tuple[int, int, int]] = []
    for rgb in plan:
        lab = srgb_to_lab(rgb)
        if delta_e2000(lab[None], id_lab).min() >= min_delta:
            out.append(tuple(int(v) for v in rgb))
            continue
        cost = delta_e2000(cand_lab, lab[None])
        if out:
            crowded = delta_e2000(cand_lab[:, None], srgb_to_lab(np.array(out, float))[None]).min(1) < 10.0
            cost = cost + 1000.0 * crowded
        out.append(tuple(int(v) for v in cand[int(np.argmin(cost))]))
    return out


@lru_cache(maxsize=8)
def _safe_grid(identity: tuple, min_delta: float) -> np.ndarray:
    """(N, 3) RGB grid colours (step 17) at least ``min_delta`` from every identity colour."""
    axis = np.arange(0, 256, 17)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3).astype(np.float64)
    d = delta_e2000(srgb_to_lab(grid)[:, None], srgb_to_lab(np.asarray(identity, float))[None]).min(1)
    return grid[d >= min_delta]


def next_keypoint_colour(used, identity=IDENTITY, min_delta: float = MIN_DELTA_E) -> tuple[int, int, int]:
    """A colour for a new keypoint: the safe colour (>= ``min_delta`` from every identity colour, and
    not dark: L* >= 40, so it shows on dark fur and feathers) farthest (CIEDE2000) from the keypoint
    colours ``used`` ((N, 3) ints 0-255)."""
    cand = _safe_grid(tuple(map(tuple, np.asarray(identity, int))), float(min_delta))
    cand = cand[srgb_to_lab(cand)[:, 0] >= 40.0]
    if not len(used):
        return tuple(int(v) for v in cand[int(np.argmax(srgb_to_lab(cand)[:, 0]))])  # the lightest
    d = delta_e2000(srgb_to_lab(cand)[:, None], srgb_to_lab(np.asarray(used, float))[None]).min(1)
    return tuple(int(v) for v in cand[int(np.argmax(d))])
