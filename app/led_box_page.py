"""LedBoxPage: the recording wizard's page where the LED box is drawn on a picture of a video's first frame.

The box is a rectangle dragged (moved, resized) over the first frame of the
chosen camera's video; it is in whole image pixels, ``(x, y, w, h)``, the pixels
``x .. x + w - 1`` by ``y .. y + h - 1`` (as ``pop3d assemble --led-box x,y,w,h``
reads it). With "find the LED automatically" (the default) the assemble step
looks for the flashing LED itself (``--led-box auto``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6 import QtWidgets

__all__ = ["LedBoxPage", "first_frame"]


def first_frame(video) -> np.ndarray:
    """(H, W, 3) uint8 RGB first frame of ``video``; raises Pop3dError naming the file."""
    import av

    from pop3d.errors import Pop3dError

    try:
        with av.open(str(video)) as container:
            for frame in container.decode(video=0):
                return frame.to_ndarray(format="rgb24")
    except (av.error.FFmpegError, OSError) as exc:
        raise Pop3dError(f"{video}: cannot read a frame ({exc})") from None
    raise Pop3dError(f"{video}: no frames")


class LedBoxPage(QtWidgets.QWizardPage):
    """Draw the LED box on the first frame of a recording video (or let assemble find it)."""

    def __init__(self, wiz) -> None:
        super().__init__(wiz)
        self.wiz = wiz
        self.setTitle("Sync LED: draw a box around the LED on the first frame")
        lay = QtWidgets.QVBoxLayout(self)
        row = QtWidgets.QHBoxLayout()
        self.camera = QtWidgets.QComboBox(self)
        self.camera.currentIndexChanged.connect(self.show_frame)
        self.auto = QtWidgets.QCheckBox("find the LED automatically in every video", self)
        self.auto.setChecked(True)
        self.auto.toggled.connect(self._on_auto)
        row.addWidget(QtWidgets.QLabel("video", self))
        row.addWidget(self.camera, 1)
        row.addWidget(self.auto)
        lay.addLayout(row)
        self.view = pg.GraphicsLayoutWidget(self)
        self.vb = self.view.addViewBox(lockAspect=True, invertY=True, enableMenu=False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.vb.addItem(self.image)
        self.roi = pg.RectROI([0, 0], [32, 32], pen=pg.mkPen(255, 64, 64, width=2), snapSize=1.0,
                              scaleSnap=True, translateSnap=True)
        self.vb.addItem(self.roi)
        self.roi.sigRegionChanged.connect(self._on_roi)
        lay.addWidget(self.view, 1)
        self.note = QtWidgets.QLabel("", self)
        self.note.setWordWrap(True)
        lay.addWidget(self.note)
        self._on_auto(True)

    def initializePage(self) -> None:
        videos = self.wiz.files.sources()
        self.camera.blockSignals(True)
        self.camera.clear()
        self.camera.addItems([Path(v).name for v in videos])
        self.camera.blockSignals(False)
        self.show_frame()

    def show_frame(self) -> None:
        """Show the first frame of the chosen video (an error is written on the page)."""
        from pop3d.errors import Pop3dError

        videos = self.wiz.files.sources()
        i = self.camera.currentIndex()
        if not 0 <= i < len(videos):
            return
        try:
            img = first_frame(videos[i])
        except Pop3dError as exc:
            self.note.setText(f"<span style='color:#c00'>{exc}</span>")
            return
        self.image.setImage(img)
        self.vb.autoRange()
        self._on_roi()

    def set_box(self, box) -> None:
        """Place the rectangle at ``(x, y, w, h)`` px and stop finding the LED automatically."""
        x, y, w, h = (float(v) for v in box)
        self.auto.setChecked(False)
        self.roi.setPos([x, y], finish=False)
        self.roi.setSize([w, h])

    def box(self):
        """``"auto"`` or ``(x, y, w, h)`` whole pixels (the ImageItem's pixel j spans [j, j + 1))."""
        if self.auto.isChecked():
            return "auto"
        (x, y), (w, h) = self.roi.pos(), self.roi.size()
        return round(x), round(y), max(round(w), 1), max(round(h), 1)

    def _on_auto(self, on: bool) -> None:
        self.roi.setVisible(not on)
        self._on_roi()

    def _on_roi(self, *_):
        b = self.box()
        self.note.setText("the assemble step finds the flashing LED in every video" if b == "auto" else
                          f"LED box x {b[0]}, y {b[1]}, w {b[2]}, h {b[3]} px (the same box for every camera)")
