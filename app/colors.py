"""Colours used by every view: bird identities, lanes, flags, and the keypoint palette rule.

A bird has one identity colour everywhere (video overlays, 3D panel, timeline).
Colours are (r, g, b) ints 0-255; :func:`as_float` converts for VTK.
Keypoints are drawn in the plan's colours moved, where needed, to at least
:data:`MIN_DELTA_E` (CIEDE2000, :func:`delta_e2000`) from every identity colour
(:func:`keypoint_colors`), so a keypoint never reads as another bird's.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["IDENTITY", "bird_color", "hex_to_rgb", "as_float", "LANE_COLORS",
           "FLAG_COLOR", "BACKGROUND", "FLOOR", "MIN_DELTA_E", "srgb_to_lab", "delta_e2000",
           "keypoint_colors"]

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


def hex_to_rgb(value: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` -> (r, g, b)."""
    h = value.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


def as_float(rgb) -> tuple[float, float, float]:
    """(r, g, b) ints 0-255 -> floats 0-1 (VTK)."""
    return tuple(c / 255.0 for c in rgb[:3])


# ----------------------------------------------------------- colour difference
#: keypoint colours drawn in the video views are at least this far (CIEDE2000) from every identity colour
MIN_DELTA_E = 20.0


def srgb_to_lab(rgb) -> np.ndarray:
    """sRGB (D65) -> CIE L*a*b*.

    Parameters
    ----------
    rgb : (..., 3) ints or floats 0-255

    Returns
    -------
    (..., 3) float64: L* (0-100), a*, b*.
    """
    c = np.asarray(rgb, np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = lin @ _SRGB_TO_XYZ.T / _D65
    d = 6.0 / 29.0
    f = np.where(xyz > d ** 3, np.cbrt(xyz), xyz / (3 * d * d) + 4.0 / 29.0)
    return np.stack([116.0 * f[..., 1] - 16.0, 500.0 * (f[..., 0] - f[..., 1]),
                     200.0 * (f[..., 1] - f[..., 2])], -1)


_SRGB_TO_XYZ = np.array([[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750],
                         [0.0193339, 0.1191920, 0.9503041]])
_D65 = np.array([0.95047, 1.0, 1.08883])


def delta_e2000(lab1, lab2) -> np.ndarray:
    """CIEDE2000 colour difference (Sharma, Wu and Dalal 2005; kL = kC = kH = 1).

    Parameters
    ----------
    lab1, lab2 : (..., 3) float, CIE L*a*b* (broadcast against each other)

    Returns
    -------
    (...) float64, dimensionless; about 1 is a just noticeable difference.
    """
    lab1, lab2 = np.broadcast_arrays(np.asarray(lab1, np.float64), np.asarray(lab2, np.float64))
    (l1, a1, b1), (l2, a2, b2) = np.moveaxis(lab1, -1, 0), np.moveaxis(lab2, -1, 0)
    c_mean = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2
    g = 0.5 * (1 - np.sqrt(c_mean ** 7 / (c_mean ** 7 + 25.0 ** 7)))
    c1, c2 = np.hypot((1 + g) * a1, b1), np.hypot((1 + g) * a2, b2)
    h1 = np.degrees(np.arctan2(b1, (1 + g) * a1)) % 360
    h2 = np.degrees(np.arctan2(b2, (1 + g) * a2)) % 360
    chroma0 = c1 * c2 == 0
    dh = h2 - h1
    dh = np.where(chroma0, 0.0, np.where(dh > 180, dh - 360, np.where(dh < -180, dh + 360, dh)))
    d_big_h = 2 * np.sqrt(c1 * c2) * np.sin(np.radians(dh) / 2)
    hs = h1 + h2
    h_mean = np.where(chroma0, hs, np.where(np.abs(h1 - h2) <= 180, hs / 2,
                                            np.where(hs < 360, (hs + 360) / 2, (hs - 360) / 2)))
    t = (1 - 0.17 * np.cos(np.radians(h_mean - 30)) + 0.24 * np.cos(np.radians(2 * h_mean))
         + 0.32 * np.cos(np.radians(3 * h_mean + 6)) - 0.20 * np.cos(np.radians(4 * h_mean - 63)))
    l_mean, cp_mean = (l1 + l2) / 2, (c1 + c2) / 2
    s_l = 1 + 0.015 * (l_mean - 50) ** 2 / np.sqrt(20 + (l_mean - 50) ** 2)
    s_c, s_h = 1 + 0.045 * cp_mean, 1 + 0.015 * cp_mean * t
    r_c = 2 * np.sqrt(cp_mean ** 7 / (cp_mean ** 7 + 25.0 ** 7))
    r_t = -np.sin(np.radians(60 * np.exp(-(((h_mean - 275) / 25) ** 2)))) * r_c
    dl, dc, dhh = (l2 - l1) / s_l, (c2 - c1) / s_c, d_big_h / s_h
    return np.sqrt(dl ** 2 + dc ** 2 + dhh ** 2 + r_t * dc * dhh)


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
