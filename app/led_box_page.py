"""LedBoxPage: the recording wizard's page where the LED box is drawn on a picture of a video's first frame.

The box is a rectangle dragged (moved, resized) over the first frame of the
chosen camera's video; it is in whole image pixels, ``(x, y, w, h)``, the pixels
``x .. x + w - 1`` by ``y .. y + h - 1`` (as ``pop3d assemble --led-box x,y,w,h``
reads it). Each camera has its own box (the LED is elsewhere in every view); a
camera left on "find the LED automatically" (the default) has the assemble step
look for the flashing LED itself (``--led-box auto``).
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
        self.boxes: dict[str, tuple] = {}  # camera -> drawn box
        self._names: list[str] = []
        self.setTitle("Sync LED: draw a box around the LED on the first frame")
        lay = QtWidgets.QVBoxLayout(self)
        row = QtWidgets.QHBoxLayout()
        self.camera = QtWidgets.QComboBox(self)
        self.camera.currentIndexChanged.connect(self.show_frame)
        self.auto = QtWidgets.QCheckBox("find the LED automatically in this video", self)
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
        from pop3d.assemble.inputs import _camera_of

        videos = self.wiz.files.sources()
        self._names = [_camera_of(Path(v)) or f"Cam{i + 1}" for i, v in enumerate(videos)]
        self.camera.blockSignals(True)
        self.camera.clear()
        self.camera.addItems([Path(v).name for v in videos])
        self.camera.blockSignals(False)
        self.show_frame()

    def current_camera(self) -> str | None:
        """The camera of the video shown."""
        i = self.camera.currentIndex()
        return self._names[i] if 0 <= i < len(self._names) else None

    def led_boxes(self):
        """``"auto"`` when no box is drawn, else ``{camera: (x, y, w, h) or "auto"}`` for every camera."""
        if not self.boxes:
            return "auto"
        return {name: self.boxes.get(name, "auto") for name in self._names}

    def box_for(self, camera: str):
        """The drawn box of ``camera`` or ``"auto"``."""
        return self.boxes.get(camera, "auto")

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
        drawn = self.boxes.get(self.current_camera())
        self.auto.blockSignals(True)
        self.auto.setChecked(drawn is None)
        self.auto.blockSignals(False)
        if drawn is not None:
            self.roi.setPos(list(drawn[:2]), finish=False)
            self.roi.setSize(list(drawn[2:]))
        self.roi.setVisible(drawn is not None)
        self._on_roi()

    def set_box(self, box) -> None:
        """Place the rectangle of the camera shown at ``(x, y, w, h)`` px (no longer found automatically)."""
        x, y, w, h = (float(v) for v in box)
        self.auto.setChecked(False)
        self.roi.setPos([x, y], finish=False)
        self.roi.setSize([w, h])

    def box(self):
        """The camera shown: ``"auto"`` or ``(x, y, w, h)`` whole pixels (ImageItem pixel j spans [j, j + 1))."""
        if self.auto.isChecked():
            return "auto"
        (x, y), (w, h) = self.roi.pos(), self.roi.size()
        return round(x), round(y), max(round(w), 1), max(round(h), 1)

    def _on_auto(self, on: bool) -> None:
        self.roi.setVisible(not on)
        self._on_roi()

    def _on_roi(self, *_):
        name, b = self.current_camera(), self.box()
        if name is not None:
            if b == "auto":
                self.boxes.pop(name, None)
            else:
                self.boxes[name] = b
        self.note.setText(f"the assemble step finds the flashing LED in {name}'s video" if b == "auto" else
                          f"{name}: LED box x {b[0]}, y {b[1]}, w {b[2]}, h {b[3]} px")
