"""MocapImportPage: the recording wizard's mo-cap import and label-swap repair.

Markers assigned to birds, label swaps repaired (:func:`pop3d.mocap.swaps.repair_swaps`),
``Raw3DTrackingData.csv`` and the ``<bird>.mp`` marker templates written into the
dataset's workspace (:func:`app.recording_jobs.import_job`, in the background); the
page lists the birds, the swaps repaired, the unassigned labels and the files written.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from PySide6 import QtWidgets

from pop3d.io.pipeline_files import raw_tracking_path
from pop3d.species import default_species

from .recording_jobs import import_job

if TYPE_CHECKING:
    from .recording_wizard import RecordingWizard

__all__ = ["MocapImportPage"]

_EVENTS_SHOWN = 50  # label swaps listed one by one


class MocapImportPage(QtWidgets.QWizardPage):
    """Page 6 of :class:`~app.recording_wizard.RecordingWizard`: import the mo-cap, repair swaps, write templates."""

    def __init__(self, wiz: RecordingWizard) -> None:
        super().__init__(wiz)
        self.wiz = wiz
        self.setTitle("Mo-cap import and swap repair")
        lay = QtWidgets.QVBoxLayout(self)
        self.run_button = QtWidgets.QPushButton("Import, repair swaps, write templates", self)
        self.run_button.clicked.connect(self.run)
        self.report = QtWidgets.QPlainTextEdit(self)
        self.report.setReadOnly(True)
        lay.addWidget(self.run_button)
        lay.addWidget(self.report, 1)

    def run(self) -> None:
        """Import in the background; :meth:`show_results` when done."""
        out = raw_tracking_path(self.wiz.files.out.text()).parent
        self.wiz.runner.start("mo-cap import", import_job, self.wiz.files.mocap.text(),
                              self.wiz.species or default_species(), out, on_done=self.show_results)

    def show_results(self, out: dict) -> None:
        """The report of :func:`~app.recording_jobs.import_job`'s result."""
        self.wiz.results["import"] = out
        lines = [f"birds: {', '.join(out['birds'])}", f"label swaps repaired: {len(out['events'])}"]
        lines += [str(e) for e in out["events"][:_EVENTS_SHOWN]]
        if out["unassigned"]:
            lines.append("not assigned: " + ", ".join(out["unassigned"]))
        lines += [f"wrote {p}" for p in out["written"]]
        self.report.setPlainText("\n".join(lines))
