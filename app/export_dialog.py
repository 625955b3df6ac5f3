"""ExportDialog: ``pop3d export`` with a form, a preview of counts per split and sample images.

The form fills :class:`pop3d.export.run.ExportOptions` (format, output folder,
frame sampling, crops, exclusions, splits). *Preview* runs the selection
(``run_export(..., dry_run=True)``: nothing is written) and shows the counts
per split and the excluded images, then draws a few of the selected images
with their exported keypoints. *Export* runs the real export in the
background (:class:`~app.job_runner.JobRunner`) with progress and Cancel.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from pop3d.errors import Pop3dError
from pop3d.export.loading import load_source
from pop3d.export.run import FORMATS, ExportOptions, run_export
from pop3d.export.select import SelectOptions, select
from pop3d.video.reader import VideoReader

from .job_runner import JobBar, JobRunner
from .pixels import cv_to_scene

if TYPE_CHECKING:
    from pop3d.state.session import Session

__all__ = ["ExportDialog"]


def _export_job(sources, options):
    yield 0.05, "selecting"
    return run_export(sources, options, progress=False)


class ExportDialog(QtWidgets.QDialog):
    """Export the session's sequence (or ``sources``) from a form.

    Parameters
    ----------
    session : pop3d.state.session.Session
    workspace : Path, the sequence's workspace (propagated results, flags, verdicts)
    parent : QWidget, optional
    sources : list of ExportSource, optional (default: loaded from the session's sequence)
    """

    def __init__(self, session: Session, workspace: str | Path, parent: QtWidgets.QWidget | None = None,
                 sources: list | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Export dataset")
        self.resize(900, 700)
        self.session, self.workspace = session, Path(workspace)
        self._sources = sources
        self.summary: dict | None = None
        self.selection = None
        self.runner = JobRunner(self)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(self._form())
        row = QtWidgets.QHBoxLayout()
        self.preview_button = QtWidgets.QPushButton("Preview", self)
        self.preview_button.clicked.connect(self.preview)
        self.export_button = QtWidgets.QPushButton("Export", self)
        self.export_button.clicked.connect(self.export)
        row.addWidget(self.preview_button)
        row.addWidget(self.export_button)
        row.addWidget(JobBar(self.runner, self), 1)
        lay.addLayout(row)
        self.counts = QtWidgets.QTableWidget(0, 5, self)
        self.counts.setHorizontalHeaderLabels(["split", "images", "instances", "sequences", "birds"])
        self.counts.verticalHeader().setVisible(False)
        self.counts.setMaximumHeight(150)
        lay.addWidget(self.counts)
        self.note = QtWidgets.QLabel("", self)
        self.note.setWordWrap(True)
        lay.addWidget(self.note)
        self.samples = pg.GraphicsLayoutWidget(self)
        lay.addWidget(self.samples, 1)
        self.runner.finished.connect(lambda _n, r: self._show_summary(r, done=True))
        self.runner.failed.connect(lambda _n, msg: self.note.setText(f"export failed: {msg.splitlines()[0]}"))

    def _form(self):
        form = QtWidgets.QFormLayout()
        self.format_box = QtWidgets.QComboBox(self)
        self.format_box.addItems(list(FORMATS))
        self.out_edit = QtWidgets.QLineEdit(str(self.workspace / "export"), self)
        self.every = QtWidgets.QSpinBox(self)
        self.every.setRange(1, 100000)
        self.every.setValue(30)
        self.n_random = QtWidgets.QSpinBox(self)
        self.n_random.setRange(0, 1000000)
        self.n_random.setSpecialValueText("all")
        self.crop = QtWidgets.QCheckBox("one image per bird (crop)", self)
        self.labels_only = QtWidgets.QCheckBox("labels only (no image files)", self)
        self.excl_flagged = QtWidgets.QCheckBox("leave out flagged frames", self)
        self.excl_flagged.setChecked(True)
        self.excl_rejected = QtWidgets.QCheckBox("leave out rejected keypoints (verdicts)", self)
        self.excl_rejected.setChecked(True)
        self.split_by = QtWidgets.QComboBox(self)
        self.split_by.addItems(["none", "sequence", "bird", "frame"])
        self.split_by.setCurrentText("frame")
        self.fractions = QtWidgets.QLineEdit("train=0.6,val=0.3,test=0.1", self)
        self.split_block = QtWidgets.QSpinBox(self)
        self.split_block.setRange(1, 100000)
        self.split_block.setValue(30)
        self.seed = QtWidgets.QSpinBox(self)
        self.seed.setRange(0, 2**31 - 1)
        for label, w in (("format", self.format_box), ("output folder", self.out_edit),
                         ("every n-th frame", self.every), ("random frames per sequence", self.n_random),
                         ("", self.crop), ("", self.labels_only), ("", self.excl_flagged), ("", self.excl_rejected),
                         ("split by", self.split_by), ("split fractions", self.fractions),
                         ("frames per split block", self.split_block), ("seed", self.seed)):
            form.addRow(label, w)
        return form

    # ----------------------------------------------------------- options
    def options(self) -> ExportOptions:
        """The ExportOptions the form describes (Pop3dError-free; bad fractions raise ValueError)."""
        fr = {}
        for part in self.fractions.text().split(","):
            if part.strip():
                name, _, v = part.partition("=")
                fr[name.strip()] = float(v)
        split = None if self.split_by.currentText() == "none" else self.split_by.currentText()
        sel = SelectOptions(every=self.every.value(), n_random=self.n_random.value() or None,
                            seed=self.seed.value(), crop=self.crop.isChecked(),
                            exclude_flagged=self.excl_flagged.isChecked(),
                            exclude_rejected=self.excl_rejected.isChecked(), split_by=split,
                            split_fractions=fr or SelectOptions().split_fractions,
                            split_block=self.split_block.value())
        opt = ExportOptions(format=self.format_box.currentText(), out=Path(self.out_edit.text()), select=sel,
                            hash_videos=False)
        if self.labels_only.isChecked():
            opt.images = None
        return opt

    def sources(self) -> list:
        """The export sources (loaded once from the session's sequence and workspace)."""
        if self._sources is None:
            self._sources = [load_source(self.session.sequence.path, workspace=self.workspace)]
        return self._sources

    # ----------------------------------------------------------- actions
    def preview(self) -> dict | None:
        """Counts per split and sample images; writes nothing."""
        try:
            opt = self.options()
            self.summary = run_export(self.sources(), opt, dry_run=True, progress=False)
            self.selection = select(self.sources(), opt.select)
        except (Pop3dError, ValueError) as exc:
            self.note.setText(f"cannot preview: {exc}")
            return None
        self._show_summary(self.summary)
        self._draw_samples()
        return self.summary

    def export(self) -> None:
        """Run the export in the background."""
        self.runner.start("export", _export_job, self.sources(), self.options())

    def _show_summary(self, summary: dict, done: bool = False) -> None:
        counts = summary.get("counts", {})
        self.counts.setRowCount(len(counts))
        for r, (split, c) in enumerate(counts.items()):
            for col, v in enumerate([split, c["images"], c["instances"], c["sequences"], c["birds"]]):
                self.counts.setItem(r, col, QtWidgets.QTableWidgetItem(str(v)))
        ex = {k: v for k, v in summary.get("excluded", {}).items() if v}
        text = "excluded: " + (", ".join(f"{k} {v}" for k, v in ex.items()) if ex else "nothing")
        if done:
            text = f"written to {summary.get('out')}; " + text
        self.note.setText(text)

    def _draw_samples(self, n: int = 4) -> None:
        self.samples.clear()
        sel = self.selection
        if sel is None or not len(sel.images["row"]):
            return
        pick = np.linspace(0, len(sel.images["row"]) - 1, min(n, len(sel.images["row"]))).astype(int)
        for j, i in enumerate(pick):
            si, c, row = (int(sel.images[k][i]) for k in ("source", "camera", "row"))
            src = sel.sources[si]
            vb = self.samples.addViewBox(row=0, col=j, lockAspect=True, invertY=True, enableMenu=False)
            img = pg.ImageItem(axisOrder="row-major")
            img.setImage(self._frame(src, c, row), autoLevels=False, levels=(0, 255))
            w, h = src.image_sizes[c]
            img.setRect(QtCore.QRectF(0, 0, float(w), float(h)))
            vb.addItem(img)
            lab = sel.labelled[si][c, row]  # (B, K)
            pts = cv_to_scene(src.points2d[c, row][lab])
            vb.addItem(pg.ScatterPlotItem(pos=pts, size=6, brush=pg.mkBrush(255, 220, 0), pxMode=True))
            self.samples.addLabel(f"{src.name[:18]} {src.camera_names[c]} frame {int(src.frames[row])} "
                                  f"({sel.images['split'][i]})", row=1, col=j, size="7pt")

    @staticmethod
    def _frame(src, c: int, row: int) -> np.ndarray:
        """The video frame (RGB uint8), or a grey canvas when there is no video."""
        w, h = (int(v) for v in src.image_sizes[c])
        if src.video_paths and Path(src.video_paths[c]).exists():
            try:
                return VideoReader(src.video_paths[c]).read(int(src.frames[row]))
            except Exception:  # a sample that cannot be decoded is drawn on grey
                pass
        s = min(1.0, 480 / max(w, 1))
        return np.full((max(int(h * s), 2), max(int(w * s), 2), 3), 60, np.uint8)
