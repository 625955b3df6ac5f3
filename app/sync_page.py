"""SyncPage: the recording wizard's LED sync of one camera, with the sync plot.

Flashes in the video (in the LED box of the LED page, or found automatically) and in
the mo-cap are matched by the sync step of ``pop3d assemble``
(:func:`app.recording_jobs.sync_job`, in the background); the page shows the step's
report and :func:`pop3d.calib.plots.plot_sync`'s picture.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from PySide6 import QtGui, QtWidgets

from pop3d.calib.plots import plot_sync
from pop3d.species import default_species

from .recording_jobs import sync_job

if TYPE_CHECKING:
    from .recording_wizard import RecordingWizard

__all__ = ["SyncPage"]


class SyncPage(QtWidgets.QWizardPage):
    """Page 4 of :class:`~app.recording_wizard.RecordingWizard`: synchronise one camera with the mo-cap."""

    def __init__(self, wiz: RecordingWizard) -> None:
        super().__init__(wiz)
        self.wiz = wiz
        self.setTitle("Sync: LED flashes in video and mo-cap")
        form = QtWidgets.QFormLayout(self)
        self.camera = QtWidgets.QSpinBox(self)
        self.camera.setRange(1, 99)
        self.sync_object = QtWidgets.QLineEdit("", self)
        self.sync_object.setPlaceholderText("found automatically (the subject whose marker count flashes)")
        self.run_button = QtWidgets.QPushButton("Find flashes and synchronise", self)
        self.run_button.clicked.connect(self.run)
        self.summary = QtWidgets.QLabel("", self)
        self.summary.setWordWrap(True)
        self.plot = QtWidgets.QLabel(self)
        self.plot.setMinimumHeight(200)
        for label, w in (("camera", self.camera),
                         ("sync object in the mo-cap", self.sync_object), ("", self.run_button),
                         ("", self.summary), ("", self.plot)):
            form.addRow(label, w)

    def run(self) -> None:
        """Synchronise the chosen camera in the background; :meth:`show_results` when done."""
        video = self.wiz.files.sources()[self.camera.value() - 1]
        box = self.wiz.led.box_for(f"Cam{self.camera.value()}")
        self.summary.setText("")
        self.wiz.runner.start("sync", sync_job, video, box, self.wiz.files.mocap.text(),
                              self.sync_object.text().strip(), self.wiz.species or default_species(),
                              f"Cam{self.camera.value()}", on_done=self.show_results)

    def show_error(self, message: str) -> None:
        """A failed sync: the reason on the page."""
        self.summary.setText(f"<span style='color:#c00'>{message.splitlines()[0]}</span>")

    def show_results(self, out: dict) -> None:
        """The report's line and warnings, and the sync plot, from :func:`~app.recording_jobs.sync_job`'s result."""
        self.wiz.results.setdefault("sync", {})[self.camera.value()] = out
        res = out["result"]
        rep = out["report"]
        self.summary.setText("\n".join([rep.line()] + [f"warning: {w}" for w in rep.warnings]))
        png = Path(tempfile.mkdtemp()) / "sync.png"
        plot_sync(res, out["signal"], out["v_on"], out["count"], out["frames"], out["m_on"], png)
        self.plot.setPixmap(QtGui.QPixmap(str(png)).scaledToWidth(700))
