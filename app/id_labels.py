"""Bird ID labels of a video view: a name in the bird's colour on a dark backing, of constant screen size,
placed by :func:`pop3d.labels_layout.place_labels` so that no label covers another label or a box line.

Labels ignore the view's zoom (``ItemIgnoresTransformations``), so they are placed in
widget pixels and their painted rectangles are read through the device transform
(their scene rectangles mean nothing).
"""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from pop3d.labels_layout import place_labels

from .pixels import cv_to_scene, image_rect

__all__ = ["make_label", "place_id_labels", "painted_rects", "box_rects"]

GAP = 2.0  # screen px between an ID label and any box line or other label


def make_label(text: str, rgb, font: QtGui.QFont) -> QtWidgets.QGraphicsRectItem:
    """A label item: dark backing rectangle (its origin is its top-left) with the name as its child."""
    name = QtWidgets.QGraphicsSimpleTextItem(text)  # cheaper than pg.TextItem
    name.setBrush(QtGui.QBrush(QtGui.QColor(*rgb)))
    name.setFont(font)
    r = name.boundingRect()
    back = QtWidgets.QGraphicsRectItem(0.0, 0.0, r.width() + 4.0, r.height() + 1.0)
    back.setBrush(QtGui.QBrush(QtGui.QColor(0, 0, 0, 160)))
    back.setPen(QtGui.QPen(QtCore.Qt.PenStyle.NoPen))
    back.setFlag(QtWidgets.QGraphicsItem.GraphicsItemFlag.ItemIgnoresTransformations)
    name.setParentItem(back)
    name.setPos(2.0, 0.0)
    back.setZValue(20)
    return back


def place_id_labels(view, labels, box_rects: dict, shown: bool) -> None:
    """Show and place ``labels`` (one per bird) next to their boxes in ``view`` (a VideoView).

    Parameters
    ----------
    view : VideoView (its ``vb`` maps widget px <-> view coordinates)
    labels : list of QGraphicsRectItem, one per bird
    box_rects : {bird: QRectF} widget px; birds without a box (or out of sight) get no label
    shown : bool
        The ``ids`` layer is on.
    """
    boxes = np.full((len(labels), 4), np.nan)
    sizes = np.array([[it.rect().width(), it.rect().height()] for it in labels]).reshape(-1, 2)
    here = QtCore.QRectF(view.rect())
    for b, r in box_rects.items():
        if r.intersects(here):  # a box out of sight gets no label (it would name nothing)
            boxes[b] = r.x(), r.y(), r.width(), r.height()
    shown_image = view.vb.mapViewToDevice(QtCore.QRectF(*image_rect(view.cam.size))).boundingRect() & here
    bounds = (shown_image.left(), shown_image.top(), shown_image.right(), shown_image.bottom())
    pos = place_labels(boxes, sizes, gap=GAP, bounds=bounds)  # on the picture, never on the margin above it
    for b, item in enumerate(labels):
        ok = shown and np.isfinite(pos[b]).all()
        item.setVisible(bool(ok))
        if ok:
            item.setPos(view.vb.mapDeviceToView(QtCore.QPointF(*pos[b])))


def painted_rects(view, labels) -> dict[int, QtCore.QRectF]:
    """Widget rectangles where the visible ``labels`` are painted, by bird index."""
    vt = view.viewportTransform()
    return {b: it.deviceTransform(vt).mapRect(it.rect()) for b, it in enumerate(labels) if it.isVisible()}


def box_rects(view, boxes) -> dict[int, QtCore.QRectF]:
    """Widget rectangles of boxes in ``view``.

    Parameters
    ----------
    boxes : list of (4,) float (x, y, w, h) OpenCV px of the original image, or None, one per bird

    Returns
    -------
    {bird: QRectF} widget px, for the birds with a box.
    """
    view.vb.updateMatrix()  # a range change maps lazily: use the transform about to be painted
    out = {}
    for b, box in enumerate(boxes):
        if box is not None:
            x, y = cv_to_scene(box[:2])
            a = view.vb.mapViewToDevice(QtCore.QPointF(x, y))
            c = view.vb.mapViewToDevice(QtCore.QPointF(x + box[2], y + box[3]))
            out[b] = QtCore.QRectF(a, c).normalized()
    return out
