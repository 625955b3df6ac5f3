"""AssemblePage: the recording wizard's last page, ``pop3d assemble`` in the background.

It runs :func:`pop3d.assemble.assemble` on the inputs of the first page (recording
videos, board views, mo-cap file, clicks) with the LED box of the LED page, so
it writes the same files as the command: the metadata row, ``CalibrationInfo/``
pickles and SyncArrays, ``Videos/``, ``POP3DAP_Data/Data/Raw3DTrackingData.csv``,
``<bird>.mp``, ``species.toml`` and the sidecar. Progress and Cancel are in the
wizard's job bar; the quality report of every step, and a refusal or an error
with its reason, are shown on the page (no dialog box).
"""

from __future__ import annotations

import queue
import threading
from typing import TYPE_CHECKING

from PySide6 import QtWidgets

from pop3d.assemble import AssembleResult, assemble
from pop3d.errors import Pop3dError

from .job_runner import Cancelled

if TYPE_CHECKING:
    from .recording_wizard import RecordingWizard

__all__ = ["AssemblePage", "assemble_job"]


def assemble_job(raw, out_root, kwargs, n_steps: int):
    """Generator job: :func:`pop3d.assemble.assemble` in a thread, its steps yielded as progress.

    Closing the generator (Cancel) stops the assembly at its next step; nothing is
    written then (the files are committed together at the end).
    """
    stop, said, box = threading.Event(), queue.Queue(), {}

    def say(text: str) -> None:
        if stop.is_set():
            raise Cancelled
        said.put(text)

    def work() -> None:
        try:
            box["result"] = assemble(raw, out_root, progress=say, **kwargs)
        except BaseException as exc:  # noqa: BLE001 (handed to the job's thread below, Cancelled included)
            box["error"] = exc

    t = threading.Thread(target=work, name="assemble", daemon=True)
    t.start()
    done, text = 0, "starting"
    try:
        while t.is_alive() or not said.empty():
            try:
                text = said.get(timeout=0.1)
                done += 1
            except queue.Empty:
                pass
            yield min(done / max(n_steps, 1), 0.99), text
    finally:
        stop.set()
        # Cancel too waits for the assembly to stop at its next step: a thread left inside OpenCV when
        # the interpreter exits is unwound through C++ frames and aborts the process.
        t.join()
    if "error" in box:
        raise box["error"]
    return box["result"]


class AssemblePage(QtWidgets.QWizardPage):
    """Run the assembly; show its report, refusals and errors on the page."""

    def __init__(self, wiz: RecordingWizard) -> None:
        super().__init__(wiz)
        self.wiz = wiz
        self.result = None
        self.setTitle("Assemble: calibrate, synchronise, pose and write the sequence")
        lay = QtWidgets.QVBoxLayout(self)
        self.markers = QtWidgets.QCheckBox("refine poses and time offsets on every marker found in the videos "
                                           "(slower; --markers-in-video)", self)
        self.run_button = QtWidgets.QPushButton("Assemble", self)
        self.run_button.clicked.connect(self.run)
        self.error = QtWidgets.QLabel("", self)
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color: #c00")
        self.report = QtWidgets.QPlainTextEdit(self)
        self.report.setReadOnly(True)
        for w in (self.markers, self.run_button, self.error):
            lay.addWidget(w)
        lay.addWidget(self.report, 1)

    def isComplete(self) -> bool:
        return self.result is not None

    def show_error(self, message: str) -> None:
        """A refusal or error, first line in red on the page; the rest (traceback) in the report."""
        lines = message.splitlines() or [""]
        self.error.setText(lines[0])
        if len(lines) > 1:
            self.report.appendPlainText("\n".join(lines[1:]))

    def run(self) -> None:
        """Start the assembly in the background (Cancel in the job bar stops it)."""
        self.error.setText("")
        self.report.clear()
        self.result = None
        self.completeChanged.emit()
        files = self.wiz.files
        try:
            raw = files.raw_trial()
            kwargs = {"species": self.wiz.species, "spec": files.spec(), "led_box": self.wiz.led.led_boxes(),
                      "trial": files.trial.text().strip() or None, "blobs": self.markers.isChecked()}
        except (Pop3dError, ValueError) as exc:
            self.show_error(str(exc))
            return
        n_steps = 3 * len(raw.cameras) + 2 + (len(raw.cameras) + 1) * self.markers.isChecked()
        self.wiz.runner.start("assemble", assemble_job, raw, files.out.text(), kwargs, n_steps,
                              on_done=self.show_result)

    def show_result(self, res: AssembleResult) -> None:
        """The report of every step and the files written."""
        self.result = res
        lines = []
        for rep in res.reports:
            lines.append(rep.line())
            lines += [f"  warning: {w}" for w in rep.warnings]
        lines.append(f"wrote {res.seq_dir} ({len(res.written)} files)")
        self.report.setPlainText("\n".join(lines))
        self.completeChanged.emit()
