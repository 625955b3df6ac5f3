"""TimelineView: the whole sequence as lanes of events, with the current-frame cursor.

A lane per bird and kind (flags, mo-cap gaps, annotated frames, QA verdicts;
with ``expanded`` one flag lane per reason). Drawing cost does not depend on
the number of frames or events: the visible range is max-pooled ("any event in
this screen column") to at most one image column per screen pixel from
per-lane cumulative sums, and shown as one ``ImageItem``. Zoomed in far enough
that a frame is wider than a pixel, columns are exactly one frame each.

Frame i is centred at x = i (it spans [i - 0.5, i + 0.5)). Left click or drag
seeks, the wheel zooms the frame axis, right or middle drag pans.

A lane that tells its events apart (``Lanes.codes``: the verdict lane) is drawn
as one layer per code in its row, in :data:`VERDICT_COLORS` (a screen column
with several shows the most serious: reject over fix over accept). The rule for
these colours: every pair of accept, reject, fix and the playhead's
:data:`PLAYHEAD_COLOR` is at least 20 apart in CIEDE2000 (a test computes it).
"""

from __future__ import annotations

import time

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from .colors import LANE_COLORS, bird_color

__all__ = ["TimelineView", "VERDICT_COLORS", "PLAYHEAD_COLOR"]

_BG = (np.array([[38, 40, 44, 255], [48, 50, 56, 255]], np.uint8))  # alternating per bird
#: verdict lane colours by :data:`pop3d.state.session.VERDICT_CODES` code (1 accept, 2 reject, 3 fix)
VERDICT_COLORS = {1: (60, 200, 80), 2: (235, 50, 70), 3: (60, 140, 255)}
#: the current-frame cursor
PLAYHEAD_COLOR = (255, 255, 255)
_LAYER_ORDER = (1, 3, 2)  # drawn in this order: a pooled column shows reject over fix over accept


class _LaneViewBox(pg.ViewBox):
    """ViewBox where the left button seeks instead of panning."""

    seek_requested = QtCore.Signal(float)

    def mouseClickEvent(self, ev):  # noqa: N802 (Qt override)
        if ev.button() == QtCore.Qt.MouseButton.LeftButton:
            ev.accept()
            self.seek_requested.emit(self.mapSceneToView(ev.scenePos()).x())
        else:
            super().mouseClickEvent(ev)

    def mouseDragEvent(self, ev, axis=None):  # noqa: N802 (Qt override)
        if ev.button() == QtCore.Qt.MouseButton.LeftButton:
            ev.accept()
            self.seek_requested.emit(self.mapSceneToView(ev.scenePos()).x())
        else:
            super().mouseDragEvent(ev, axis=0)

    def wheelEvent(self, ev, axis=None):  # noqa: N802 (Qt override)
        super().wheelEvent(ev, axis=0)


class TimelineView(pg.PlotWidget):
    """Timeline of a :class:`~pop3d.state.session.Session`, bound to its Playhead.

    Parameters
    ----------
    session : Session, optional
        Shown at once when given; see :meth:`set_session`.
    parent : QWidget, optional

    Attributes
    ----------
    last_draw_ms : float
        Time of the last image rebuild (pooling + ``setImage``), ms.
    drawn_frame : int
        Frame at which the cursor was last placed.
    """

    drawn = QtCore.Signal()

    def __init__(self, session=None, parent=None) -> None:
        super().__init__(parent, viewBox=_LaneViewBox())
        self.setMinimumHeight(120)
        self.setBackground((24, 25, 28))
        self._vb = self.getViewBox()
        self._vb.invertY(True)
        self._vb.setMouseEnabled(x=True, y=False)
        self._vb.setMenuEnabled(False)
        self.hideButtons()
        self.getPlotItem().setClipToView(True)
        left = self.getPlotItem().getAxis("left")
        font = QtGui.QFont()
        font.setPointSize(7)
        left.setStyle(tickFont=font, hideOverlappingLabels=False, tickLength=0)
        left.setWidth(110)
        self._image = pg.ImageItem(axisOrder="row-major")
        self.addItem(self._image)
        self._cursor = pg.InfiniteLine(pos=0, angle=90, movable=False,
                                       pen=pg.mkPen(PLAYHEAD_COLOR, width=2))
        self.addItem(self._cursor)
        self._session = None
        self._expanded = False
        self._cumsum = np.zeros((0, 1), np.int32)
        self._layer_masks: list = []
        self._layer_row = np.zeros(0, np.intp)
        self._n_rows = 0
        self._colors = np.zeros((0, 4), np.uint8)
        self._rows_bg = np.zeros((0, 4), np.uint8)
        self.lanes = None
        self.last_draw_ms = 0.0
        self.drawn_frame = -1
        self._vb.sigXRangeChanged.connect(self._on_range_changed)
        self._vb.sigResized.connect(self._on_range_changed)
        self._vb.seek_requested.connect(self._on_seek)
        self.verdict_legend = QtWidgets.QLabel(_legend_html(), self)  # what the verdict colours mean
        self.verdict_legend.setAttribute(QtCore.Qt.WidgetAttribute.WA_TransparentForMouseEvents)
        self.verdict_legend.adjustSize()
        if session is not None:
            self.set_session(session)

    # ------------------------------------------------------------ public
    def set_session(self, session) -> None:
        """Show ``session``'s lanes and follow its Playhead."""
        if self._session is not None:
            self._session.playhead.frame_changed.disconnect(self._on_frame_changed)
            self._session.data_changed.disconnect(self.reload)
        self._session = session
        session.playhead.frame_changed.connect(self._on_frame_changed)
        session.data_changed.connect(self.reload)
        self.reload()
        self.show_range(0, session.n_frames - 1)
        self._on_frame_changed(session.playhead.frame)

    def set_expanded(self, expanded: bool) -> None:
        """One flag lane per reason (True) or one per bird (False)."""
        if bool(expanded) != self._expanded:
            self._expanded = bool(expanded)
            self.reload()

    @property
    def expanded(self) -> bool:
        """Whether flags are split by reason."""
        return self._expanded

    def reload(self) -> None:
        """Rebuild lanes from the session (after new flags, gaps or annotations)."""
        if self._session is None:
            return
        self.set_lanes(self._session.lanes(self._expanded))

    def set_lanes(self, lanes) -> None:
        """Show precomputed lanes.

        Parameters
        ----------
        lanes : pop3d.state.session.Lanes
            ``masks`` (L, F) bool, ``bird`` (L,), ``kind`` (L,), ``names`` (L,).
        """
        self.lanes = lanes
        masks = np.asarray(lanes.masks, bool)
        layers, rows, colors = self._layers(lanes, masks)
        self._cumsum = self._sums(layers, masks.shape[1])
        self._layer_masks = [m.copy() for m in layers]  # copies: a caller may change its masks in place
        self._layer_row = np.array(rows, np.intp)
        self._colors = np.array(colors, np.uint8).reshape(-1, 4)
        self._n_rows = masks.shape[0]
        self._rows_bg = _BG[np.asarray(lanes.bird, np.int64) % 2] if len(lanes.bird) else _BG[:0]
        axis = self.getPlotItem().getAxis("left")
        axis.setTicks([[(i + 0.5, n) for i, n in enumerate(lanes.names)]])
        self._vb.setYRange(0, max(1, masks.shape[0]), padding=0)
        self._vb.setLimits(xMin=-0.5, xMax=max(masks.shape[1], 1) - 0.5,
                           minXRange=min(5, max(masks.shape[1], 1)))
        self.redraw()

    def _sums(self, layers, n_frames: int) -> np.ndarray:
        """(layers, F + 1) int32 running counts; only the layers that changed since the last call are redone
        (a verdict changes one lane: 36,000 frames x 60 layers cost 12 ms in full)."""
        old = self._layer_masks
        cs = self._cumsum
        same_shape = len(old) == len(layers) and cs.shape == (len(layers), n_frames + 1)
        if not same_shape:
            cs = np.zeros((len(layers), n_frames + 1), np.int32)
        for i, m in enumerate(layers):
            if not same_shape or not np.array_equal(m, old[i]):
                np.cumsum(m, out=cs[i, 1:])
        return cs

    def _layers(self, lanes, masks):
        """(masks, row of each, RGBA of each): one per lane, or one per code of a lane with codes."""
        layers, rows, colors = [], [], []
        codes = lanes.codes
        for r, (kind, bird) in enumerate(zip(lanes.kind, lanes.bird)):
            lane_codes = None if codes is None or kind != "verdicts" else np.asarray(codes[r])
            if lane_codes is None or not lane_codes.any():
                layers.append(masks[r]), rows.append(r), colors.append(self._lane_color(kind, bird))
                continue
            for code in _LAYER_ORDER:
                layers.append(masks[r] & (lane_codes == code)), rows.append(r)
                colors.append((*VERDICT_COLORS[code], 255))
        return layers, rows, colors

    def show_range(self, first: float, last: float) -> None:
        """Zoom the frame axis to [first, last] (frames, inclusive)."""
        self._vb.setXRange(first - 0.5, last + 0.5, padding=0)

    def visible_range(self) -> tuple[float, float]:
        """The frame-axis range now shown, (x0, x1)."""
        (x0, x1), _ = self._vb.viewRange()
        return x0, x1

    def redraw(self) -> None:
        """Re-pool the visible range into the lane image."""
        t0 = time.perf_counter()
        n_lanes, n_frames = self._n_rows, self._cumsum.shape[1] - 1
        if n_lanes == 0 or n_frames <= 0:
            self._image.clear()
            return
        x0, x1 = self.visible_range()
        i0 = int(np.clip(np.floor(x0 + 0.5), 0, n_frames - 1))
        i1 = int(np.clip(np.ceil(x1 + 0.5), i0 + 1, n_frames))
        width_px = max(1, int(self._vb.width()))
        n_cols = max(1, min(width_px, i1 - i0))
        edges = np.rint(np.linspace(i0, i1, n_cols + 1)).astype(np.intp)
        hit = (self._cumsum[:, edges[1:]] - self._cumsum[:, edges[:-1]]) > 0  # (layers, n_cols)
        top = np.full((n_lanes, n_cols), -1, np.intp)  # the layer shown in each row and column
        for i, r in enumerate(self._layer_row):
            top[r][hit[i]] = i
        img = np.where((top >= 0)[:, :, None], self._colors[np.maximum(top, 0)], self._rows_bg[:, None, :])
        self._image.setImage(img, autoLevels=False, levels=(0, 255))
        self._image.setRect(QtCore.QRectF(i0 - 0.5, 0, i1 - i0, n_lanes))
        self.last_draw_ms = (time.perf_counter() - t0) * 1e3
        self.drawn.emit()

    def frame_at(self, x: float) -> int:
        """Frame under scene x (frames are centred on integers)."""
        return int(np.floor(x + 0.5))

    def resizeEvent(self, ev):  # noqa: N802 (Qt override)
        super().resizeEvent(ev)
        legend = self.__dict__.get("verdict_legend")  # None while the base class is built
        if legend is not None:
            legend.move(2, max(self.height() - legend.height() - 1, 0))  # the empty corner under the lane names

    # ---------------------------------------------------------- handlers
    def _lane_color(self, kind: str, bird: int) -> tuple[int, int, int, int]:
        rgb = bird_color(bird) if kind.startswith("flags") else LANE_COLORS.get(kind, (200, 200, 200))
        return (*rgb, 255)

    def _on_range_changed(self, *_) -> None:
        self.redraw()

    def _on_seek(self, x: float) -> None:
        if self._session is not None:
            self._session.playhead.frame = self.frame_at(x)

    def _on_frame_changed(self, frame: int) -> None:
        self._cursor.setValue(frame)
        x0, x1 = self.visible_range()
        if not x0 <= frame <= x1:  # keep the cursor in view during playback
            span = x1 - x0
            self._vb.setXRange(frame - span * 0.1, frame + span * 0.9, padding=0)
        self.drawn_frame = int(frame)


def _legend_html() -> str:
    """'verdict: accept reject fix', each word in its lane colour."""
    words = [f"<span style='color:#{r:02x}{g:02x}{b:02x}'>{name}</span>"
             for name, (r, g, b) in zip(("accept", "reject", "fix"), (VERDICT_COLORS[c] for c in (1, 2, 3)))]
    return "<span style='color:#aaaaaa; font-size:7pt'>verdicts:<br>" + " ".join(words) + "</span>"
