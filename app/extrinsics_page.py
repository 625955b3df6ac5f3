"""ExtrinsicsPage: the recording wizard's camera pose from hand clicks of one tracked marker.

Click the marker in a camera's frames (any number of frames); its mo-cap positions at
those video frames (through the camera's sync) give the camera pose
(:func:`pop3d.calib.extrinsics.solve_extrinsics`), with the RMS and the image and volume
coverage of the clicks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import pyqtgraph as pg
from PySide6 import QtWidgets

from pop3d.calib import extrinsics
from pop3d.mocap.importers import read_mocap
from pop3d.video.reader import VideoReader

from .pixels import cv_to_scene, scene_to_cv

if TYPE_CHECKING:
    from .recording_wizard import RecordingWizard

__all__ = ["ExtrinsicsPage", "MIN_CLICKS"]

#: clicked frames the pose needs
MIN_CLICKS = 6


class ExtrinsicsPage(QtWidgets.QWizardPage):
    """Page 5 of :class:`~app.recording_wizard.RecordingWizard`: click a tracked marker, solve the camera pose.

    Attributes
    ----------
    clicks : dict[int, (2,) float64]
        Video frame -> the marker's OpenCV px position clicked there.
    """

    def __init__(self, wiz: RecordingWizard) -> None:
        super().__init__(wiz)
        self.wiz = wiz
        self.setTitle("Extrinsics: click a tracked marker")
        self.clicks: dict[int, np.ndarray] = {}  # video frame -> (2,) px
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(self._controls())
        self.view = pg.GraphicsLayoutWidget(self)
        self.vb = self.view.addViewBox(lockAspect=True, invertY=True, enableMenu=False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.dots = pg.ScatterPlotItem(size=10, symbol="+", pen=pg.mkPen(255, 60, 60, width=2))
        self.vb.addItem(self.image)
        self.vb.addItem(self.dots)
        self.view.scene().sigMouseClicked.connect(self._on_click)
        lay.addWidget(self.view, 1)
        self.result = QtWidgets.QLabel("", self)
        lay.addWidget(self.result)

    def _controls(self) -> QtWidgets.QHBoxLayout:
        """Camera, marker label and frame fields and the Solve button, in a row."""
        row = QtWidgets.QHBoxLayout()
        self.camera = QtWidgets.QSpinBox(self)
        self.camera.setRange(1, 99)
        self.marker = QtWidgets.QLineEdit(self)
        self.frame = QtWidgets.QSpinBox(self)
        self.frame.setRange(0, 10**7)
        self.frame.valueChanged.connect(lambda _v: self.load_frame())
        self.solve_button = QtWidgets.QPushButton("Solve pose", self)
        self.solve_button.clicked.connect(self.solve)
        for label, w in (("camera", self.camera), ("marker label", self.marker), ("frame", self.frame)):
            row.addWidget(QtWidgets.QLabel(label, self))
            row.addWidget(w)
        row.addWidget(self.solve_button)
        return row

    def load_frame(self) -> None:
        """Show the chosen frame of the chosen camera's video (or say why not)."""
        srcs = self.wiz.files.sources()
        if not srcs:
            return
        try:
            img = VideoReader(srcs[self.camera.value() - 1]).read(self.frame.value())
        except Exception as exc:  # not a video (an image folder) or past the end: say so
            self.result.setText(f"cannot show frame {self.frame.value()}: {exc}")
            return
        self.image.setImage(img, autoLevels=False, levels=(0, 255))

    def add_click(self, frame: int, xy_px: npt.ArrayLike) -> None:
        """Record the marker at ``xy_px`` (OpenCV px) in video frame ``frame``."""
        self.clicks[int(frame)] = np.asarray(xy_px, float)
        pts = cv_to_scene(np.array(list(self.clicks.values())).reshape(-1, 2))
        self.dots.setData(pos=pts)

    def _on_click(self, ev) -> None:
        p = self.vb.mapSceneToView(ev.scenePos())
        self.add_click(self.frame.value(), scene_to_cv(np.array([p.x(), p.y()])))

    def solve(self) -> extrinsics.ExtrinsicsResult | None:
        """Solve the camera pose from the clicks (needs this camera's intrinsics and sync); the result on the page."""
        cam_i = self.camera.value()
        intr = self.wiz.results.get("intrinsics", {}).get(f"Cam{cam_i}")
        sync = self.wiz.results.get("sync", {}).get(cam_i)
        if intr is None or sync is None or len(self.clicks) < MIN_CLICKS:
            self.result.setText("needs the intrinsics and the sync of this camera and at least 6 clicked frames")
            return None
        frames = np.array(sorted(self.clicks))
        px = np.array([self.clicks[f] for f in frames])
        mocap = read_mocap(self.wiz.files.mocap.text())
        label = self.marker.text().strip()
        if label not in mocap.labels:
            self.result.setText(f"no marker {label!r} in {self.wiz.files.mocap.text()}")
            return None
        X = extrinsics.points_from_mocap(mocap, label, sync["result"].sync, frames)
        res = intr["result"]
        volume = mocap.points[:, mocap.labels.index(label)]
        out = extrinsics.solve_extrinsics(X, px, res.K, res.dist, res.size, volume=volume)
        self.wiz.results.setdefault("extrinsics", {})[cam_i] = out
        text = (f"Cam{cam_i}: pose from {len(frames)} frames, rms {out.rms_px:.2f} px, image coverage "
                f"{out.image_coverage:.0%}, volume coverage {out.volume_coverage:.0%}")
        if not out.volume_coverage >= 0.3:
            text += ": click the marker in more of the volume (far, near, high, low) to fix the depth"
        self.result.setText(text)
        return out
