"""How different two colours look: CIEDE2000 (ΔE00) between sRGB colours.

The app's colour rules are stated in ΔE00 (e.g. "verdict colours at least 20
apart from each other and from the playhead"); this module computes it so tests
can check them. sRGB (D65) -> CIE L*a*b* -> ΔE00 as in Sharma, Wu and Dalal
(2005), "The CIEDE2000 color-difference formula" (kL = kC = kH = 1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["srgb_to_lab", "delta_e2000", "delta_e2000_lab"]

_M = np.array([[0.4124564, 0.3575761, 0.1804375],
               [0.2126729, 0.7151522, 0.0721750],
               [0.0193339, 0.1191920, 0.9503041]])
_WHITE = np.array([0.95047, 1.0, 1.08883])


def srgb_to_lab(rgb) -> np.ndarray:
    """(..., 3) sRGB ints 0-255 -> (..., 3) CIE L*a*b* (D65)."""
    c = np.asarray(rgb, float)[..., :3] / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = lin @ _M.T / _WHITE
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], -1)


def delta_e2000(rgb_a, rgb_b) -> np.ndarray:
    """CIEDE2000 difference of sRGB colours (..., 3) ints 0-255 (broadcast); 0 = same, ~2.3 = just noticeable."""
    return delta_e2000_lab(srgb_to_lab(rgb_a), srgb_to_lab(rgb_b))


def delta_e2000_lab(lab_a, lab_b) -> np.ndarray:
    """CIEDE2000 difference of CIE L*a*b* colours (..., 3) (broadcast)."""
    L1, a1, b1 = np.moveaxis(np.asarray(lab_a, float), -1, 0)
    L2, a2, b2 = np.moveaxis(np.asarray(lab_b, float), -1, 0)
    c_bar = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2
    g = 0.5 * (1 - np.sqrt(c_bar ** 7 / (c_bar ** 7 + 25.0 ** 7)))
    a1p, a2p = a1 * (1 + g), a2 * (1 + g)
    c1p, c2p = np.hypot(a1p, b1), np.hypot(a2p, b2)
    h1p = np.degrees(np.arctan2(b1, a1p)) % 360
    h2p = np.degrees(np.arctan2(b2, a2p)) % 360
    dL, dC = L2 - L1, c2p - c1p
    dh = h2p - h1p
    dh = np.where(c1p * c2p == 0, 0, np.where(dh > 180, dh - 360, np.where(dh < -180, dh + 360, dh)))
    dH = 2 * np.sqrt(c1p * c2p) * np.sin(np.radians(dh / 2))
    L_bar, C_bar = (L1 + L2) / 2, (c1p + c2p) / 2
    hsum = h1p + h2p
    h_bar = np.where(c1p * c2p == 0, hsum,
                     np.where(np.abs(h1p - h2p) <= 180, hsum / 2, np.where(hsum < 360, (hsum + 360) / 2,
                                                                            (hsum - 360) / 2)))
    t = (1 - 0.17 * np.cos(np.radians(h_bar - 30)) + 0.24 * np.cos(np.radians(2 * h_bar))
         + 0.32 * np.cos(np.radians(3 * h_bar + 6)) - 0.20 * np.cos(np.radians(4 * h_bar - 63)))
    s_l = 1 + 0.015 * (L_bar - 50) ** 2 / np.sqrt(20 + (L_bar - 50) ** 2)
    s_c, s_h = 1 + 0.045 * C_bar, 1 + 0.015 * C_bar * t
    r_t = (-2 * np.sqrt(C_bar ** 7 / (C_bar ** 7 + 25.0 ** 7))
           * np.sin(np.radians(60 * np.exp(-(((h_bar - 275) / 25) ** 2)))))
    return np.sqrt((dL / s_l) ** 2 + (dC / s_c) ** 2 + (dH / s_h) ** 2 + r_t * (dC / s_c) * (dH / s_h))
