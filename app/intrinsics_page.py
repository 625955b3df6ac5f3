"""IntrinsicsPage: the recording wizard's board detections and intrinsic calibration.

Board detection in every ``n``-th image of each camera's board views, in the background
(:func:`app.recording_jobs.intrinsics_job`), then a table (boards found, views used, RMS
px, coverage) and a gallery of detections with their corners drawn.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pyqtgraph as pg
from PySide6 import QtWidgets

from .pixels import cv_to_scene
from .recording_jobs import intrinsics_job

if TYPE_CHECKING:
    from .recording_wizard import RecordingWizard

__all__ = ["IntrinsicsPage"]


class IntrinsicsPage(QtWidgets.QWizardPage):
    """Page 2 of :class:`~app.recording_wizard.RecordingWizard`: detect the board, calibrate each camera."""

    def __init__(self, wiz: RecordingWizard) -> None:
        super().__init__(wiz)
        self.wiz = wiz
        self.setTitle("Intrinsics: board detections and calibration")
        lay = QtWidgets.QVBoxLayout(self)
        row = QtWidgets.QHBoxLayout()
        self.step = QtWidgets.QSpinBox(self)
        self.step.setRange(1, 10000)
        self.step.setValue(1)
        self.run_button = QtWidgets.QPushButton("Detect and calibrate", self)
        self.run_button.clicked.connect(self.run)
        row.addWidget(QtWidgets.QLabel("every n-th frame", self))
        row.addWidget(self.step)
        row.addWidget(self.run_button)
        lay.addLayout(row)
        self.table = QtWidgets.QTableWidget(0, 5, self)
        self.table.setHorizontalHeaderLabels(["camera", "boards", "views used", "rms px", "coverage"])
        self.table.setMaximumHeight(140)
        lay.addWidget(self.table)
        self.gallery = pg.GraphicsLayoutWidget(self)
        lay.addWidget(self.gallery, 1)

    def run(self) -> None:
        """Detect and calibrate in the background; :meth:`show_results` when done."""
        p = self.wiz.files
        self.wiz.runner.start("intrinsics", intrinsics_job, p.board_sources(), p.spec(), self.step.value(),
                              p.board_cameras(), on_done=self.show_results)

    def show_results(self, out: dict) -> None:
        """Fill the table and the gallery from :func:`~app.recording_jobs.intrinsics_job`'s result."""
        self.wiz.results["intrinsics"] = out
        self.table.setRowCount(len(out))
        self.gallery.clear()
        for r, (name, v) in enumerate(out.items()):
            res = v["result"]
            for c, text in enumerate([name, v["n_detections"], len(res.used), f"{res.rms:.3f}", f"{res.coverage:.0%}"]):
                self.table.setItem(r, c, QtWidgets.QTableWidgetItem(str(text)))
            for j, (label, thumb, corners) in enumerate(v["gallery"][:6]):
                vb = self.gallery.addViewBox(row=2 * r, col=j, lockAspect=True, invertY=True, enableMenu=False)
                vb.addItem(pg.ImageItem(thumb, axisOrder="row-major"))
                vb.addItem(pg.ScatterPlotItem(pos=cv_to_scene(corners), size=4, brush=pg.mkBrush(0, 255, 0)))
                self.gallery.addLabel(f"{name} {label}", row=2 * r + 1, col=j, size="7pt")
