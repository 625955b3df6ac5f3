"""BatchDialog: ``pop3d batch`` over the open dataset root, with progress per task and Cancel.

The batch runs in a child process (``python -m pop3d batch ROOT --steps ... --events``,
a :class:`QtCore.QProcess`), so the GUI never blocks and Dask's worker processes
belong to that child, not to the app. The child prints one JSON line per event
(:mod:`pop3d.cli.cmd_batch`): the planned tasks fill the table, each finished task
sets its row's status (done / skipped / failed, with the reason or the one-line error),
and the last line gives the exit code. *Cancel* interrupts the child (SIGINT: the batch
cancels its tasks and closes its cluster; finished tasks keep their records, so a later
batch continues where this one stopped), then kills it if it does not stop.

:func:`install_batch_action` adds *Batch...* to a Tools menu.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from pop3d.batch.plan import STEPS
from pop3d.export.run import FORMATS
from pop3d.io.metadata import METADATA_NAME

__all__ = ["BatchDialog", "install_batch_action", "dataset_root_of"]

_COLUMNS = ("task", "status", "seconds", "reason / error")
_COLOURS = {"done": "#1b7f3b", "skipped": "#8a6d00", "failed": "#b00020", "running": "#555555"}


def dataset_root_of(sequence_path) -> Path:
    """The dataset root above a sequence folder (``ROOT/PigeonNN/<trial>``), else the sequence itself."""
    seq = Path(sequence_path).resolve()
    root = seq.parent.parent
    return root if (root / METADATA_NAME).is_file() else seq


class BatchDialog(QtWidgets.QDialog):
    """Start a batch over ``root``; shows each task's status as it finishes.

    Parameters
    ----------
    root : Path, dataset root (or one sequence folder).
    parent : QWidget, optional

    Attributes
    ----------
    results : dict, key -> status record of every finished task.
    exit_code : int or None, the batch's exit code once it ended (130: cancelled).
    """

    batch_ended = QtCore.Signal(int)

    def __init__(self, root: str | Path, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Batch over the dataset")
        self.resize(820, 600)
        self.root = Path(root)
        self.results: dict[str, dict] = {}
        self.rows: dict[str, int] = {}
        self.exit_code: int | None = None
        self.cancelled = False
        self._buffer = b""
        self.process = QtCore.QProcess(self)
        self.process.readyReadStandardOutput.connect(self._read)
        self.process.finished.connect(self._ended)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(QtWidgets.QLabel(f"dataset root: {self.root}", self))
        lay.addLayout(self._form())
        row = QtWidgets.QHBoxLayout()
        self.start_button = QtWidgets.QPushButton("Start", self)
        self.start_button.clicked.connect(self.start)
        self.cancel_button = QtWidgets.QPushButton("Cancel", self)
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel)
        self.bar = QtWidgets.QProgressBar(self)
        self.bar.setFormat("%v / %m tasks")
        row.addWidget(self.start_button)
        row.addWidget(self.cancel_button)
        row.addWidget(self.bar, 1)
        lay.addLayout(row)
        self.table = QtWidgets.QTableWidget(0, len(_COLUMNS), self)
        self.table.setHorizontalHeaderLabels(list(_COLUMNS))
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        lay.addWidget(self.table, 1)
        self.status = QtWidgets.QLabel("not started", self)
        self.status.setWordWrap(True)
        lay.addWidget(self.status)

    def _form(self) -> QtWidgets.QFormLayout:
        form = QtWidgets.QFormLayout()
        steps = QtWidgets.QHBoxLayout()
        self.step_boxes = {}
        for s in STEPS:
            box = QtWidgets.QCheckBox(s, self)
            box.setChecked(s in ("run", "qa"))
            self.step_boxes[s] = box
            steps.addWidget(box)
        form.addRow("steps", steps)
        self.workers = QtWidgets.QSpinBox(self)
        self.workers.setRange(1, max(1, os.cpu_count() or 1) * 4)
        self.workers.setValue(min(os.cpu_count() or 1, 2))
        form.addRow("worker processes", self.workers)
        self.force = QtWidgets.QCheckBox("run every task again (--force)", self)
        form.addRow("", self.force)
        self.format_box = QtWidgets.QComboBox(self)
        self.format_box.addItems(list(FORMATS))
        self.out_edit = QtWidgets.QLineEdit(str(self.root / "export"), self)
        self.export_options = QtWidgets.QLineEdit("", self)
        self.export_options.setPlaceholderText("e.g. --split sequence --every 5 --no-images")
        form.addRow("export format", self.format_box)
        form.addRow("export folder", self.out_edit)
        form.addRow("export options", self.export_options)
        return form

    # ------------------------------------------------------------ commands
    def steps(self) -> list[str]:
        return [s for s, box in self.step_boxes.items() if box.isChecked()]

    def arguments(self) -> list[str]:
        """The ``pop3d batch`` command line the form describes (without the interpreter)."""
        args = ["-m", "pop3d", "batch", str(self.root), "--steps", ",".join(self.steps()),
                "--workers", str(self.workers.value()), "--events"]
        if self.force.isChecked():
            args.append("--force")
        if "export" in self.steps():
            args += ["--format", self.format_box.currentText(), "--out", self.out_edit.text()]
            if self.export_options.text().strip():
                args.append(f"--export-options={self.export_options.text().strip()}")
        return args

    def start(self) -> bool:
        """Start the batch in a child process (refused with no step or while one runs)."""
        if self.running() or not self.steps():
            self.status.setText("choose at least one step" if not self.steps() else "a batch is running")
            return False
        self.results, self.rows, self.exit_code, self.cancelled, self._buffer = {}, {}, None, False, b""
        self.table.setRowCount(0)
        self.bar.setRange(0, 1)
        self.bar.setValue(0)
        self.process.setWorkingDirectory(str(Path.cwd()))
        self.process.start(sys.executable, self.arguments())
        self.start_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.status.setText("planning ...")
        return True

    def running(self) -> bool:
        return self.process.state() != QtCore.QProcess.ProcessState.NotRunning

    def cancel(self) -> None:
        """Interrupt the batch (SIGINT, then kill after 15 s)."""
        if not self.running():
            return
        self.cancelled = True
        self.status.setText("cancelling ...")
        pid = self.process.processId()
        if pid and hasattr(signal, "SIGINT") and os.name == "posix":
            os.kill(int(pid), signal.SIGINT)
        else:
            self.process.terminate()
        QtCore.QTimer.singleShot(15000, self._kill_if_running)

    def _kill_if_running(self) -> None:
        if self.running():
            self.process.kill()

    # ------------------------------------------------------------ events
    def _read(self) -> None:
        self._buffer += bytes(self.process.readAllStandardOutput())
        *lines, self._buffer = self._buffer.split(b"\n")
        for line in lines:
            try:
                event = json.loads(line)
            except ValueError:
                continue
            if isinstance(event, dict):
                self._event(event)

    def _event(self, ev: dict) -> None:
        kind = ev.get("event")
        if kind == "planned":
            self.bar.setRange(0, len(ev["tasks"]))
            for t in ev["tasks"]:
                self._row(t["key"], "waiting", "", "")
            self.status.setText(f"{len(ev['tasks'])} tasks planned; starting the cluster ...")
        elif kind == "scheduler":
            self.status.setText(f"running on {ev['scheduler']}")
        elif kind == "task":
            self.results[ev["key"]] = ev
            text = ev.get("error") or ev.get("reason") or ""
            self._row(ev["key"], ev["status"], f"{ev.get('seconds', 0):.1f}", text)
            self.bar.setValue(len(self.results))

    def _row(self, key: str, status: str, seconds: str, text: str) -> None:
        if key not in self.rows:
            self.rows[key] = self.table.rowCount()
            self.table.insertRow(self.rows[key])
        r = self.rows[key]
        for c, value in enumerate((key, status, seconds, text)):
            item = QtWidgets.QTableWidgetItem(value)
            if c == 1 and status in _COLOURS:
                item.setForeground(QtGui.QColor(_COLOURS[status]))
            self.table.setItem(r, c, item)

    def counts(self) -> dict:
        """Finished tasks by status."""
        return {s: sum(r["status"] == s for r in self.results.values()) for s in ("done", "skipped", "failed")}

    def _ended(self, code: int, _status) -> None:
        self._read()
        self.exit_code = int(code)
        c = self.counts()
        if self.cancelled and code != 0:
            head = "cancelled"
        elif self.cancelled:  # it ended on its own before the interrupt reached it: say what happened
            head = "finished before Cancel took effect"
        elif code == 0:
            head = "finished"
        else:
            err = bytes(self.process.readAllStandardError()).decode(errors="replace").strip().splitlines()
            head = f"finished with exit code {code}" + (f": {err[-1]}" if err and not self.results else "")
        self.status.setText(f"{head}: {c['done']} done, {c['skipped']} skipped, {c['failed']} failed")
        self.start_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        self.batch_ended.emit(self.exit_code)

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:  # noqa: N802 (Qt override)
        self.cancel()
        super().closeEvent(event)


def install_batch_action(tools_menu: QtWidgets.QMenu, window, root=None) -> QtGui.QAction:
    """Add *Batch...* to ``tools_menu``: opens a :class:`BatchDialog` over ``root``.

    ``root`` defaults to the dataset root above the window's open sequence
    (:func:`dataset_root_of`). The dialog is kept as ``window.batch_dialog``.
    """
    def open_dialog() -> BatchDialog:
        r = Path(root) if root is not None else dataset_root_of(window.session.sequence.path)
        dlg = getattr(window, "batch_dialog", None)
        if dlg is None or dlg.root != r:
            dlg = BatchDialog(r, window)
            window.batch_dialog = dlg
        dlg.show()
        dlg.raise_()
        return dlg

    action = tools_menu.addAction("Batch...")
    action.triggered.connect(open_dialog)
    return action
