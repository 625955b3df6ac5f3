"""The per-bird overlays of one camera's video view, drawn from the session arrays of a frame.

Keypoints (filled in the keypoint colour, ringed in the bird's), markers, predictions
(detector, in the keypoint colour), skeletons (thicker for the selected bird), boxes and
the ID labels' items. pyqtgraph items in the view's ViewBox, in scene px (see
:mod:`app.pixels`); no widget: :class:`~app.video_view.VideoView` owns one and places
the ID labels (which need its screen geometry). Symbols and widths:
:data:`app.overlay_style.STYLES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
from PySide6 import QtGui, QtWidgets

from .colors import bird_color, keypoint_colors
from .id_labels import make_label
from .overlay_style import MARKER_FILL, SELECTED_WIDTH, STYLES
from .pixels import cv_to_scene

if TYPE_CHECKING:
    from pop3d.state.session import Session

__all__ = ["BirdItems", "FrameOverlays", "SCATTERS"]

#: the overlays drawn as one scatter per view
SCATTERS = ("keypoints", "markers", "predictions")


@dataclass
class BirdItems:
    """One bird's items in a view."""

    skeleton: pg.PlotCurveItem
    box: pg.PlotCurveItem
    label: QtWidgets.QGraphicsRectItem  # dark backing with the name as its child


class FrameOverlays:
    """The overlay items of camera ``camera`` of ``session``, added to ``view_box``.

    Attributes
    ----------
    birds : list of BirdItems
        By bird index.
    scatter : dict[str, pg.ScatterPlotItem]
        One per name of :data:`SCATTERS`.
    pens, pens_selected : list of QPen
        Skeleton pens by bird (normal, selected).
    id_pen : dict[str, list of QPen]
        Identity-coloured rings of ``keypoints`` and ``markers``, by bird.
    """

    def __init__(self, view_box: pg.ViewBox, session: Session, camera: int) -> None:
        self.session = session
        self.camera = int(camera)
        nb, sp = len(session.birds), session.species
        ident = [bird_color(b) for b in range(nb)]
        kpc = keypoint_colors([k.rgb for k in sp.keypoints])
        st = STYLES
        self.id_pen = {n: [pg.mkPen(*c, width=st[n].width) for c in ident] for n in ("keypoints", "markers")}
        self._kp_brush = [pg.mkBrush(*c) for c in kpc]
        self._pred_pen = [pg.mkPen(*c, width=st["predictions"].width) for c in kpc]
        # point index (P) -> keypoint index (K), -1 for markers
        self._point_kp = np.full(sp.n_points, -1, np.intp)
        self._point_kp[sp.keypoint_point_index] = np.arange(len(sp.keypoints))
        self.pens = [pg.mkPen(*c, width=st["skeleton"].width) for c in ident]
        self.pens_selected = [pg.mkPen(*c, width=SELECTED_WIDTH) for c in ident]
        self.scatter = {n: pg.ScatterPlotItem(symbol=st[n].symbol, size=st[n].size, pxMode=True) for n in SCATTERS}
        self.scatter["markers"].setBrush(pg.mkBrush(*MARKER_FILL))
        font = QtGui.QFont()
        font.setBold(True)
        self.birds: list[BirdItems] = []
        for b in range(nb):
            skel = pg.PlotCurveItem(pen=self.pens[b], connect="pairs")
            box = pg.PlotCurveItem(pen=pg.mkPen(*ident[b], width=st["boxes"].width))  # solid: dashes paint slowly
            label = make_label(session.birds[b], ident[b], font)
            for it in (skel, box, label):
                view_box.addItem(it)
            self.birds.append(BirdItems(skel, box, label))
        for it in self.scatter.values():
            view_box.addItem(it)
        self._scale = 1.0

    def draw(self, frame: int, on: dict[str, bool]) -> None:
        """Draw ``frame``'s points, predictions, skeletons and boxes; ``on``: {layer: shown}."""
        s, sp = self.session, self.session.species
        pts = cv_to_scene(s.points2d[self.camera, frame])  # (B, P, 2)
        ok = np.isfinite(pts).all(-1)
        birds = np.broadcast_to(np.arange(pts.shape[0])[:, None], ok.shape)
        kp = ok & ~sp.point_is_marker[None] if on["keypoints"] else np.zeros_like(ok)
        kidx = np.broadcast_to(self._point_kp[None], ok.shape)[kp]
        self.scatter["keypoints"].setData(pos=pts[kp], brush=[self._kp_brush[k] for k in kidx],
                                          pen=[self.id_pen["keypoints"][b] for b in birds[kp]])
        mk = ok & sp.point_is_marker[None] if on["markers"] else np.zeros_like(ok)
        self.scatter["markers"].setData(pos=pts[mk], pen=[self.id_pen["markers"][b] for b in birds[mk]],
                                        brush=pg.mkBrush(*MARKER_FILL))
        self._draw_predictions(frame, on["predictions"])
        for b, items in enumerate(self.birds):
            self._draw_skeleton(b, items, pts[b], on["skeleton"])
            self._draw_box(b, items, frame, on["boxes"])

    def box(self, b: int, frame: int) -> np.ndarray | None:
        """(4,) OpenCV px box (x, y, w, h) of bird ``b`` at ``frame`` in this camera, or None."""
        if self.session.bbox is None or frame < 0:
            return None
        box = self.session.bbox[self.camera, frame, b]
        return box if np.isfinite(box).all() else None

    def scale_symbols(self, scale: float) -> None:
        """Symbols at ``scale`` times their style's size (redrawn only when it moved by more than 2%)."""
        if abs(scale - self._scale) > 0.02:
            self._scale = scale
            for name, item in self.scatter.items():
                item.setSize(STYLES[name].size * scale)

    def points(self, name: str) -> np.ndarray:
        """(N, 2) float64 scene px now drawn by the scatter ``name`` (subtract 0.5 for OpenCV px)."""
        x, y = self.scatter[name].getData()
        return np.stack([x, y], -1) if x is not None else np.zeros((0, 2))

    def _draw_skeleton(self, b: int, items: BirdItems, pts, shown: bool) -> None:
        """Bird ``b``'s skeleton from its (P, 2) scene px points; thicker when it is the selected bird."""
        edges = self.session.species.skeleton_index
        items.skeleton.setPen(self.pens_selected[b] if b == self.session.selected_bird else self.pens[b])
        seg = pts[edges] if len(edges) else np.zeros((0, 2, 2))  # (E, 2, 2)
        seg = seg[np.isfinite(seg).all(axis=(1, 2))].reshape(-1, 2)
        if not shown:
            seg = seg[:0]
        items.skeleton.setData(seg[:, 0], seg[:, 1], connect="pairs")

    def _draw_box(self, b: int, items: BirdItems, frame: int, shown: bool) -> None:
        box = self.box(b, frame)
        if not shown or box is None:
            items.box.setData([], [])
            return
        x, y = cv_to_scene(box[:2])
        w, h = box[2:]
        items.box.setData([x, x + w, x + w, x, x], [y, y, y + h, y + h, y])

    def _draw_predictions(self, frame: int, shown: bool) -> None:
        pred = self.session.predictions
        item = self.scatter["predictions"]
        if pred is None or not shown:
            item.setData(pos=np.zeros((0, 2)))
            return
        p = cv_to_scene(pred[self.camera, frame])  # (B, K, 2)
        ok = np.isfinite(p).all(-1)
        kk = np.broadcast_to(np.arange(p.shape[1])[None], ok.shape)[ok]
        item.setData(pos=p[ok], pen=[self._pred_pen[k] for k in kk], brush=None)
