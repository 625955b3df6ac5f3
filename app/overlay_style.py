"""How each overlay layer is drawn in the video views: symbol, size, line width, colour source.

One table shared by the views (:mod:`app.video_view`), the annotation controller
(clicks, reprojections) and the legend (:mod:`app.overlay_legend`), so the legend
shows the symbols exactly as drawn. Sizes are screen pixels (``pxMode``), so at
1x a symbol covers a few pixels of a bird, whatever the zoom.

``colour``: ``"keypoint"`` = the keypoint's display colour (:func:`app.colors.keypoint_colors`),
``"identity"`` = the bird's colour; ``outline`` likewise for the symbol's rim.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LayerStyle", "STYLES"]


@dataclass(frozen=True)
class LayerStyle:
    """Drawing of one layer.

    Attributes
    ----------
    kind : str
        ``"symbol"`` (a scatter), ``"line"`` (segments), ``"box"`` or ``"text"``.
    symbol : str
        pyqtgraph symbol (``"o"``, ``"s"``, ``"x"``, ``"+"``) for ``kind == "symbol"``.
    size : float
        Symbol size, screen px.
    width : float
        Line (or symbol rim) width, screen px.
    colour : str
        ``"keypoint"``, ``"identity"`` or ``"none"`` (hollow symbol): the fill, or the pen of lines.
    outline : str
        Rim of a filled symbol: ``"identity"``, ``"keypoint"`` or ``"none"``.
    """

    kind: str
    symbol: str = ""
    size: float = 0.0
    width: float = 1.0
    colour: str = "identity"
    outline: str = "none"


STYLES = {
    "keypoints": LayerStyle("symbol", "o", 7.0, 1.5, colour="keypoint", outline="identity"),
    "skeleton": LayerStyle("line", width=1.0, colour="identity"),
    "markers": LayerStyle("symbol", "s", 4.0, 1.0, colour="marker", outline="identity"),
    "boxes": LayerStyle("box", width=1.0, colour="identity"),
    "ids": LayerStyle("text", colour="identity"),
    "predictions": LayerStyle("symbol", "x", 8.0, 1.5, colour="none", outline="keypoint"),
    "clicks": LayerStyle("symbol", "+", 13.0, 2.0, colour="none", outline="keypoint"),
    "reprojections": LayerStyle("symbol", "o", 11.0, 1.2, colour="none", outline="keypoint"),
}

#: fill of mo-cap markers (light grey: a marker is a real object, not a body part)
MARKER_FILL = (225, 225, 225)
#: selected bird's skeleton width, screen px
SELECTED_WIDTH = 2.0
