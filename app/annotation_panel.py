"""AnnotationPanel: bird and keypoint picker, frames to annotate, template building and propagation.

* Bird (combo) and keypoint (list; keys 1-9 pick the first nine, ` and ~ step
  through all of them, a click in the list picks any): the list shows each
  keypoint's live status in the current frame (views clicked, residual).
* Not visible / Delete act on the current keypoint in the last view clicked.
* Frames: the annotated frames of the bird (a tick = used for the template:
  untick to reject a frame) and suggested frames (:func:`pop3d.annotation.suggest.suggest_frames`);
  double click jumps there.
* Template: built from the ticked frames in the background
  (:func:`pop3d.pipeline.steps.step_template`), saved per bird in the workspace
  (``Data/<bird>.template.json``, reusable for every sequence of the same bird-day:
  "Templates from..." picks another sequence's ``Data`` folder); the table shows
  for the current bird each keypoint's status (good / uncertain / refused), its
  uncertainty (mm), the clicks used, the reason the command line prints, what
  to do next (:mod:`pop3d.state.template_report`) and the clicks that disagree;
  the line under it counts over the annotated birds only.
* Propagate runs :func:`pop3d.pipeline.steps.step_propagate` in the background;
  the views update when it is done.

The panel holds no data: it reads the document and calls the :class:`~app.annotation_tools.AnnotationTools` actions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from pop3d.annotation.suggest import suggest_frames
from pop3d.state.template_report import annotated_birds, template_headline, template_rows

if TYPE_CHECKING:
    from pop3d.review.document import EditDocument

    from .annotation_tools import AnnotationTools


__all__ = ["AnnotationPanel", "TEMPLATE_COLUMNS"]

#: columns of the template table
TEMPLATE_COLUMNS = ("keypoint", "uncert. mm", "status", "views", "frames", "reason", "what next",
                    "disagreeing clicks")
_STATUS_COLORS = {"good": (120, 220, 120), "uncertain": (240, 200, 80), "refused": (255, 120, 90)}


def _swatch(rgb) -> QtGui.QIcon:
    pm = QtGui.QPixmap(12, 12)
    pm.fill(QtGui.QColor(*rgb))
    return QtGui.QIcon(pm)


class AnnotationPanel(QtWidgets.QWidget):
    """The annotation dock's contents.

    Parameters
    ----------
    tools : app.annotation_tools.AnnotationTools
    """

    def __init__(self, tools: AnnotationTools, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.tools = tools
        self.ctrl = tools.controller
        self.session = tools.window.session
        self.suggested: list[int] = []
        self.rejected_frames: set[int] = set()
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(self._build_picker())
        lay.addWidget(self._build_keypoints(), 3)
        lay.addLayout(self._build_point_buttons())
        lay.addWidget(self._build_frames(), 2)
        lay.addWidget(self._build_template(), 3)
        self.ctrl.live_changed.connect(self._on_live)
        self.ctrl.selection_changed.connect(self._sync_selection)
        self.fill_frames()  # the tools call it again whenever the clicks change
        self._on_live(self.ctrl.live)

    @property
    def doc(self) -> EditDocument:
        """The edit document (the tools' current one)."""
        return self.tools.doc

    # ------------------------------------------------------------ building
    def _build_picker(self):
        row = QtWidgets.QHBoxLayout()
        self.bird_box = QtWidgets.QComboBox(self)
        self.bird_box.addItems(list(self.session.birds))
        self.bird_box.currentIndexChanged.connect(self._on_bird)
        self.enable_box = QtWidgets.QCheckBox("clicks annotate", self)
        self.enable_box.setChecked(True)
        self.enable_box.toggled.connect(lambda on: setattr(self.ctrl, "enabled", bool(on)))
        row.addWidget(QtWidgets.QLabel("Bird", self))
        row.addWidget(self.bird_box, 1)
        row.addWidget(self.enable_box)
        return row

    def _build_keypoints(self):
        self.kp_list = QtWidgets.QListWidget(self)
        for k, kp in enumerate(self.ctrl.species.keypoints):
            key = f"{k + 1}  " if k < 9 else "   "
            item = QtWidgets.QListWidgetItem(_swatch(kp.rgb), f"{key}{kp.name}")
            self.kp_list.addItem(item)
        self.kp_list.currentRowChanged.connect(lambda r: self.ctrl.set_keypoint(r) if r >= 0 else None)
        self.kp_list.setCurrentRow(self.ctrl.keypoint)
        return self.kp_list

    def _build_point_buttons(self):
        row = QtWidgets.QHBoxLayout()
        self.hidden_button = QtWidgets.QPushButton("Not visible (N)", self)
        self.hidden_button.clicked.connect(lambda: self.ctrl.mark_not_visible())
        self.delete_button = QtWidgets.QPushButton("Delete (Del)", self)
        self.delete_button.clicked.connect(lambda: self.ctrl.delete())
        self.camera_label = QtWidgets.QLabel("", self)
        for w in (self.hidden_button, self.delete_button, self.camera_label):
            row.addWidget(w)
        return row

    def _build_frames(self):
        box = QtWidgets.QGroupBox("Frames (tick = use for the template; double click = go)", self)
        lay = QtWidgets.QVBoxLayout(box)
        self.frame_list = QtWidgets.QListWidget(box)
        self.frame_list.itemDoubleClicked.connect(self._go_to_item)
        self.frame_list.itemChanged.connect(self._on_frame_ticked)
        row = QtWidgets.QHBoxLayout()
        self.suggest_button = QtWidgets.QPushButton("Suggest frames", box)
        self.suggest_button.clicked.connect(self.suggest)
        self.n_suggest = QtWidgets.QSpinBox(box)
        self.n_suggest.setRange(1, 100)
        self.n_suggest.setValue(8)
        row.addWidget(self.suggest_button)
        row.addWidget(self.n_suggest)
        lay.addWidget(self.frame_list)
        lay.addLayout(row)
        return box

    def _build_template(self):
        box = QtWidgets.QGroupBox("Template (body frame) and propagation", self)
        lay = QtWidgets.QVBoxLayout(box)
        row = QtWidgets.QHBoxLayout()
        self.template_button = QtWidgets.QPushButton("Build template", box)
        self.template_button.clicked.connect(lambda: self.tools.build_template())
        self.propagate_button = QtWidgets.QPushButton("Propagate", box)
        self.propagate_button.clicked.connect(lambda: self.tools.propagate())
        self.reuse_button = QtWidgets.QPushButton("Templates from...", box)
        self.reuse_button.clicked.connect(self._choose_templates)
        for w in (self.template_button, self.propagate_button, self.reuse_button):
            row.addWidget(w)
        self.template_table = QtWidgets.QTableWidget(0, len(TEMPLATE_COLUMNS), box)
        self.template_table.setHorizontalHeaderLabels(list(TEMPLATE_COLUMNS))
        head = self.template_table.horizontalHeader()
        head.setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.ResizeToContents)  # never clipped: it scrolls
        head.setStretchLastSection(False)
        self.template_table.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarPolicy.ScrollBarAsNeeded)
        self.template_table.setTextElideMode(QtCore.Qt.TextElideMode.ElideNone)
        self.template_table.verticalHeader().setVisible(False)
        self.template_table.itemDoubleClicked.connect(self._go_to_disagreeing)
        self.template_label = QtWidgets.QLabel("", box)
        self.template_label.setWordWrap(True)
        lay.addLayout(row)
        lay.addWidget(self.template_table)
        lay.addWidget(self.template_label)
        return box

    # ------------------------------------------------------------ frames
    def annotated_frames(self, bird: int | None = None) -> list[int]:
        """Frames with at least one entry for ``bird`` (default: the current one)."""
        b = self.ctrl.bird if bird is None else bird
        frames, _, st = self.doc.annotations.arrays()
        return [int(f) for i, f in enumerate(frames) if st[:, i, b].any()]

    def template_frames(self) -> list[int]:
        """Annotated frames (any bird) that are ticked for the template."""
        return [f for f in self.doc.annotations.frames() if f not in self.rejected_frames]

    def fill_frames(self) -> None:
        """Relist the annotated and suggested frames."""
        self.frame_list.blockSignals(True)
        self.frame_list.clear()
        for f in self.annotated_frames():
            item = QtWidgets.QListWidgetItem(f"frame {f}  (annotated)")
            item.setData(QtCore.Qt.ItemDataRole.UserRole, f)
            item.setFlags(item.flags() | QtCore.Qt.ItemFlag.ItemIsUserCheckable)
            item.setCheckState(QtCore.Qt.CheckState.Unchecked if f in self.rejected_frames
                               else QtCore.Qt.CheckState.Checked)
            self.frame_list.addItem(item)
        done = set(self.annotated_frames())
        for f in self.suggested:
            if f not in done:
                item = QtWidgets.QListWidgetItem(f"frame {f}  (suggested)")
                item.setData(QtCore.Qt.ItemDataRole.UserRole, f)
                item.setForeground(QtGui.QColor(120, 170, 255))
                self.frame_list.addItem(item)
        self.frame_list.blockSignals(False)

    def suggest(self) -> list[int]:
        """Suggest frames for the current bird (diverse orientations, seen well)."""
        s = self.session
        sug = suggest_frames(s.points3d, s.cameras, s.species, self.ctrl.bird, n=self.n_suggest.value(),
                             annotated=self.annotated_frames())
        self.suggested = sorted(int(f) for f in sug.frames)
        self.fill_frames()
        return self.suggested

    def _go_to_item(self, item) -> None:
        self.session.playhead.frame = int(item.data(QtCore.Qt.ItemDataRole.UserRole))

    def _on_frame_ticked(self, item) -> None:
        f = int(item.data(QtCore.Qt.ItemDataRole.UserRole))
        if item.checkState() == QtCore.Qt.CheckState.Checked:
            self.rejected_frames.discard(f)
        else:
            self.rejected_frames.add(f)

    # ------------------------------------------------------------ template
    def show_template(self, summary: dict) -> None:
        """Fill the table from a :func:`~pop3d.pipeline.steps.step_template` summary (the current bird)."""
        bird = self.session.birds[self.ctrl.bird]
        dis = [d for d in summary.get("disagreeing", []) if d["bird"] == bird]
        frames = summary.get("n_views_frames", {}).get(bird, {})
        rows = template_rows(summary, bird) if bird in annotated_birds(summary) else []
        t = self.template_table
        t.setRowCount(len(rows))
        for r, row in enumerate(rows):
            bad = [d for d in dis if d["keypoint"] == row.keypoint]
            cells = [row.keypoint, "-" if row.uncertainty_mm is None else f"{row.uncertainty_mm:.2f}", row.status,
                     str(row.n_views), str((frames.get(row.keypoint) or ["", ""])[1]), row.reason, row.next_step,
                     "; ".join(f"{d['camera']} f{d['frame']} ({d['residual_px']:.1f} px)" for d in bad)]
            for c, text in enumerate(cells):
                item = QtWidgets.QTableWidgetItem(text)
                item.setFlags(item.flags() & ~QtCore.Qt.ItemFlag.ItemIsEditable)
                item.setToolTip(f"{row.keypoint}: {row.status}; {row.reason}" + (f"; {row.next_step}" if
                                                                                  row.next_step else ""))
                if bad:
                    item.setData(QtCore.Qt.ItemDataRole.UserRole, int(bad[0]["frame"]))
                if c == 2 or bad:
                    item.setForeground(QtGui.QColor(*_STATUS_COLORS.get(row.status, (255, 120, 90))))
                t.setItem(r, c, item)
        t.resizeColumnsToContents()
        head = template_headline(summary)
        mine = "" if rows else f"{bird}: not annotated (no keypoint clicked). "
        self.template_label.setText(
            f"{mine}{head}; click noise {summary.get('sigma_click_px', float('nan')):.2f} px; "
            f"saved per bird in {self.doc.root / 'Data'}")

    def _go_to_disagreeing(self, item) -> None:
        f = item.data(QtCore.Qt.ItemDataRole.UserRole)
        if f is not None:
            self.session.playhead.frame = int(f)

    def _choose_templates(self) -> None:
        folder = QtWidgets.QFileDialog.getExistingDirectory(self, "Data folder with <bird>.template.json "
                                                            "of the same bird-day")
        if folder:
            self.tools.templates_dir = folder
            self.template_label.setText(f"propagation uses the templates in {folder}")

    # ------------------------------------------------------------ handlers
    def _on_bird(self, index: int) -> None:
        if index >= 0 and index != self.ctrl.bird:
            self.ctrl.set_bird(index)
            self.fill_frames()
            if self.tools.last_template:
                self.show_template(self.tools.last_template)

    def _sync_selection(self) -> None:
        if self.kp_list.currentRow() != self.ctrl.keypoint:
            self.kp_list.setCurrentRow(self.ctrl.keypoint)
        if self.bird_box.currentIndex() != self.ctrl.bird:
            self.bird_box.setCurrentIndex(self.ctrl.bird)
        self.camera_label.setText(f"view: {self.session.cameras[self.ctrl.active_camera].name}")

    def _on_live(self, live) -> None:
        if live is None:
            return
        b = self.ctrl.bird
        names = self.ctrl.species.keypoint_names
        for k in range(self.kp_list.count()):
            key = f"{k + 1}  " if k < 9 else "   "
            n_hidden = sum(self.doc.annotations.get(c, live.frame, b, k) == "not_visible"
                           for c in range(len(self.session.cameras)))
            status = live.describe(b, k) if np.isfinite(live.clicks[:, b, k, 0]).any() else "not clicked"
            if n_hidden:
                status += f", not visible in {n_hidden}"
            self.kp_list.item(k).setText(f"{key}{names[k]}   [{status}]")
        self._sync_selection()
