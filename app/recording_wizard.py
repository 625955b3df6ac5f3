"""RecordingWizard: a new recording, from videos and mo-cap to a sequence ready to annotate.

Pages (each runs the same :mod:`pop3d.calib` functions as the ``pop3d calibrate``,
``pop3d sync`` and ``pop3d mocap`` commands, in the background with progress):

1. **Recording** (:class:`app.recording_files_page.RecordingFilesPage`): the recording
   videos, the board views (one folder or video per camera, separately), the mo-cap file
   (Vicon CSV, C3D or raw tracking CSV), the marker clicks, the ChArUco board, the trial
   name and the dataset root.
2. **Intrinsics** (:class:`app.intrinsics_page.IntrinsicsPage`): board detection in every
   source, with a gallery of detections (corners drawn), then the calibration (RMS per camera).
3. **Sync LED** (:class:`app.led_box_page.LedBoxPage`): the LED box dragged on the
   first frame of a video, or found automatically.
4. **Sync** (:class:`app.sync_page.SyncPage`): flashes in video and mo-cap matched in the
   LED box (:func:`pop3d.calib.ledsync.synchronise`); the sync plot is shown.
5. **Extrinsics** (:class:`app.extrinsics_page.ExtrinsicsPage`): click a tracked marker in a
   camera's frames (any number of frames); its mo-cap positions at those video frames give
   the camera pose (:func:`pop3d.calib.extrinsics.solve_extrinsics`).
6. **Mo-cap import** (:class:`app.mocap_import_page.MocapImportPage`): markers assigned to
   birds, label swaps repaired (:func:`pop3d.mocap.swaps.repair_swaps`),
   ``Raw3DTrackingData.csv`` and ``<bird>.mp`` templates written.
7. **Assemble** (:class:`app.assemble_page.AssemblePage`): ``pop3d assemble`` on the same
   inputs, writing the same files; "Finish" hands the sequence on to annotation.

Pages 2, 4, 5 and 6 look at single steps (detections, the sync plot, a pose from
hand clicks); the sequence is written by page 7. A failed step shows its reason on its
page; long steps run in the background (the jobs: :mod:`app.recording_jobs`) with
progress and Cancel (the job bar).

What each page computed is kept in :attr:`RecordingWizard.results`.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from pop3d.species import Species

from .assemble_page import AssemblePage
from .extrinsics_page import ExtrinsicsPage
from .intrinsics_page import IntrinsicsPage
from .job_runner import JobBar, JobRunner
from .led_box_page import LedBoxPage
from .mocap_import_page import MocapImportPage
from .recording_files_page import RecordingFilesPage
from .sync_page import SyncPage

__all__ = ["RecordingWizard"]


class RecordingWizard(QtWidgets.QWizard):
    """The new-recording wizard (see the module docstring).

    Signals
    -------
    sequence_ready(str)
        Finish was pressed: the output sequence folder, to open for annotation.
    """

    sequence_ready = QtCore.Signal(str)

    def __init__(self, parent: QtWidgets.QWidget | None = None, species: Species | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("New recording")
        self.resize(960, 760)
        self.species = species
        self.results: dict = {}
        self.runner = JobRunner(self)
        self.files = RecordingFilesPage(self)
        self.intrinsics = IntrinsicsPage(self)
        self.led = LedBoxPage(self)
        self.sync = SyncPage(self)
        self.extrinsics = ExtrinsicsPage(self)
        self.mocap_import = MocapImportPage(self)
        self.assemble = AssemblePage(self)
        for page in (self.files, self.intrinsics, self.led, self.sync, self.extrinsics, self.mocap_import,
                     self.assemble):
            self.addPage(page)
        self.job_bar = JobBar(self.runner, self)
        self.setSideWidget(self.job_bar)
        self.runner.failed.connect(self.show_error)
        self.finished.connect(self._on_finished)

    def show_error(self, name: str, message: str) -> None:
        """A failed step: its reason on the page it belongs to (never a blocking dialog)."""
        page = self.assemble if name == "assemble" else self.currentPage()
        if hasattr(page, "show_error"):
            page.show_error(message)
        else:
            self.job_bar.label.setText(f"{name} failed: {message.splitlines()[0]}")

    def _on_finished(self, ok: int) -> None:
        self.runner.shutdown()  # closed while a step runs: it stops at its next step, nothing left running
        res = self.assemble.result
        if ok and res is not None:
            self.sequence_ready.emit(str(res.seq_dir))
