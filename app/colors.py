"""Colours used by every view: bird identities, lanes, flags.

A bird has one identity colour everywhere (video overlays, 3D panel, timeline).
Colours are (r, g, b) ints 0-255; :func:`as_float` converts for VTK.
"""

from __future__ import annotations

__all__ = ["IDENTITY", "bird_color", "hex_to_rgb", "as_float", "LANE_COLORS",
           "FLAG_COLOR", "BACKGROUND", "FLOOR"]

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
