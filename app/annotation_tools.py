"""The app's annotation and review tools: annotation, templates, propagation, QA review, verdicts, export, wizards.

:class:`AnnotationTools` is a component owned by the main window
(:meth:`~app.main_window.MainWindow.add_tools`), built from explicit dependencies:
the session, the edit document of the workspace, the video views and the 3D panel
(with the window's ``scene_ready`` signal, so a 3D panel built later gets the live
points too). It adds:

* an **Annotate** dock (:class:`~app.annotation_panel.AnnotationPanel`) and the
  :class:`~app.annotation_controller.AnnotationController` over the video views;
* a **Review** dock (:class:`~app.review_panel.ReviewPanel`);
* a job bar in the status bar (:class:`~app.job_runner.JobBar`): propagation,
  template building, QA and gap filling run in the background with Cancel;
* menus and shortcuts: Edit (Undo Ctrl+Z, Redo Ctrl+Shift+Z / Ctrl+Y, Save Ctrl+S,
  keypoints 1-9, next / previous keypoint ` and Shift+` for any number of keypoints,
  Not visible N, Delete Del), Annotate (panel F2, Build template Ctrl+T,
  Propagate Ctrl+P, Suggest frames), Review (panel F3, Accept A, Reject R, Fix X,
  each moving on to the next unreviewed flag, Next unreviewed flag U, Run QA,
  Fill gaps), Tools (Export, Species editor, New recording, Batch).

F2 and F3 open their dock, bring it to the front when it is open behind the
other one, and close it when it is in front. The docks scroll rather than
squeeze the videos.

All edits live in a :class:`pop3d.review.document.EditDocument` in the
session's workspace: journaled before they are applied, recovered on the next
start after a crash. Every change of the session's arrays goes through a
``Session`` method that emits its event (``set_lanes``, ``set_annotated_frame``,
``set_bird_points``, ``fill_points``, ``select_bird``); clicks annotate only in
annotation mode (the Annotate dock shown).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PySide6 import QtCore, QtWidgets

from pop3d.errors import ConflictError
from pop3d.annotation.store import AnnotationStore
from pop3d.review.document import EditDocument
from pop3d.state.template_report import propagation_headline, template_headline
from pop3d.workspace import Workspace

from .annotation_controller import AnnotationController
from .annotation_panel import AnnotationPanel
from .background_jobs import clicks_copy, gapfill_job, propagate_job, qa_job, template_job
from .edit_workspace import open_document, workspace_for
from .fixed_points import FixedPoints
from .flag_review import FlagReview
from .job_runner import JobBar, JobRunner
from .review_panel import ReviewPanel
from .species_editor import SpeciesEditor
from .tool_docks import first_width, make_dock, toggle_dock
from .tool_menus import build_tool_menus

if TYPE_CHECKING:
    from pop3d.state.session import Session

    from .main_window import MainWindow

__all__ = ["AnnotationTools", "JOB_MESSAGE_MS"]

log = logging.getLogger(__name__)

# Imported when opened, not here: the export dialog (pop3d.export, ~360 ms) and the recording wizard
# (pop3d.assemble, pop3d.calib, ~670 ms): extra import time on top of the window's modules, min of 3 runs
# (benchmarks/bench_app_imports.py, load 17 on 2 cores); neither is needed to show the window.

#: how long a finished job's line stays in the status bar (ms)
JOB_MESSAGE_MS = 15000


class AnnotationTools:
    """The annotation and review tools of one MainWindow (see the module docstring).

    Parameters
    ----------
    session : Session
    window : MainWindow
        Gives the video views, the 3D panel, its ``scene_ready`` signal, the menu and status bars.
    workspace : path, optional
        Where edits go (default :func:`workspace_for`).

    Attributes
    ----------
    window : MainWindow
    doc : EditDocument
    controller : AnnotationController
    runner : JobRunner
    annotation_panel : AnnotationPanel
    review_panel : ReviewPanel
    flag_review : app.flag_review.FlagReview
        Verdict keys that move on to the next unreviewed flag; the verdict lane's kinds.
    templates_dir : str or None, folder of templates reused for propagation (None: the workspace)
    last_template : dict or None, the summary of the last template build
    fixed : FixedPoints
        The document's fixes laid over the session's propagated points.
    """

    def __init__(self, session: Session, window: MainWindow, workspace: str | Path | None = None) -> None:
        self.window = window
        s = self.session = session
        self.root = Path(workspace) if workspace is not None else workspace_for(s)
        self.doc: EditDocument = open_document(self.root, s, window)
        self.templates_dir: str | None = None
        self.last_template: dict | None = None
        self.last_error = ""
        self._shut = False
        self.fixed = FixedPoints(s)
        self.runner = JobRunner(window)
        self.controller = AnnotationController(s, self.doc, window.grid.views, window.scene,
                                               scene_ready=window.scene_ready, parent=window)
        self.annotation_panel = AnnotationPanel(self)
        self.review_panel = ReviewPanel(self)
        self.flag_review = FlagReview(self)
        self._build_docks()
        self._build_job_bar()
        self.undo_action, self.redo_action, self.batch_action = build_tool_menus(self)
        self._wire(self.doc, True)
        self._update_lanes()
        self.fixed.apply_all(self.doc.fixes)
        self._on_history()
        self._show_opened()
        self.poll_timer = QtCore.QTimer(window)
        self.poll_timer.setInterval(1000)  # a change made by the CLI shows within 2 s
        self.poll_timer.timeout.connect(self.poll_workspace)
        self.poll_timer.start()

    def _build_docks(self) -> None:
        """The Annotate and Review docks, tabbed on the right (Annotate in front); Annotate shown = annotation mode."""
        w, right = self.window, QtCore.Qt.DockWidgetArea.RightDockWidgetArea
        self.annotation_dock = make_dock(w, "Annotate", self.annotation_panel, right)
        self.review_dock = make_dock(w, "Review", self.review_panel, right)
        w.tabifyDockWidget(self.annotation_dock, self.review_dock)
        self._dock_sized = False
        self.annotation_dock.raise_()
        self.annotation_dock.toggleViewAction().toggled.connect(self._set_annotation_mode)

    def _build_job_bar(self) -> None:
        """The job bar in the status bar; a finished job's line is cleared after :data:`JOB_MESSAGE_MS`.

        A permanent widget, left of the frame status: QStatusBar hides its other widgets while a
        temporary message shows, and a relayout (the progress bar appearing) shows them again
        under the message, so the two lines were drawn over each other."""
        self.job_bar = JobBar(self.runner, self.window)
        self.window.statusBar().insertPermanentWidget(0, self.job_bar)
        self.runner.failed.connect(self._on_job_failed)
        self._job_label_timer = QtCore.QTimer(self.window)
        self._job_label_timer.setSingleShot(True)
        self._job_label_timer.timeout.connect(lambda: self.job_bar.label.setText(""))
        for sig in (self.runner.finished, self.runner.failed, self.runner.cancelled):
            sig.connect(lambda *_: self._job_label_timer.start(JOB_MESSAGE_MS))

    def _show_opened(self) -> None:
        """'*' in the title for unsaved edits; the document's notice or recovered edits in the status bar."""
        w = self.window
        if "[*]" not in w.windowTitle():
            w.setWindowTitle(w.windowTitle() + " [*]")  # unsaved edits show as '*'
        if self.doc.notice:
            w.statusBar().showMessage(self.doc.notice, 15000)
        elif self.doc.recovered:
            w.statusBar().showMessage(f"recovered {self.doc.recovered} unsaved edits from the journal", 10000)

    def poll_workspace(self) -> list:
        """Show what another process changed in the workspace (edits, flags, propagation); called every second."""
        s = self.session
        if self.doc.reload_changed():  # verdicts, fixes or clicks written by another process
            self._update_lanes()
            self.fixed.apply_all(self.doc.fixes)
            self.annotation_panel.fill_frames()
            self.review_panel.refresh_verdicts()
            self.refresh_views()
        if s.workspace is None or Path(s.workspace.root) != Path(self.root):
            return []
        changed = s.poll_workspace()
        if any(p.name == s.workspace.propagation_path.name for p in changed):
            self.fixed.forget()
            self.fixed.apply_all(self.doc.fixes)
            self.refresh_views()
        if any(p.name == s.workspace.flags_path.name for p in changed):
            self.review_panel.reload()
        return changed

    def set_workspace(self, root: str | Path) -> None:
        """Edit into another workspace: the current document is closed (its journal kept), the other opened."""
        root = Path(root)
        if root == self.root:
            return
        self._wire(self.doc, False)
        self.doc.close()
        self.fixed.restore()  # back to the propagated values before applying the new fixes
        self.root = root
        self.doc = open_document(root, self.session, self.window)
        self.controller.set_doc(self.doc)
        self._wire(self.doc, True)
        self._update_lanes()
        self.fixed.apply_all(self.doc.fixes)
        self.annotation_panel.fill_frames()
        self.review_panel.refresh_verdicts()
        self._on_history()
        self.refresh_views()

    def _wire(self, doc, on: bool) -> None:
        pairs = [(doc.history.changed, self._on_history), (doc.annotations.changed, self._on_annotation_changed),
                 (doc.annotations.changed, self.annotation_panel.fill_frames),
                 (doc.verdicts.changed, self._on_verdict_changed),
                 (doc.verdicts.changed, self.review_panel.refresh_verdicts), (doc.fixes.changed, self._on_fix_changed)]
        for sig, slot in pairs:
            sig.connect(slot) if on else sig.disconnect(slot)

    # ------------------------------------------------------------ building
    def show_docks(self, visible: bool) -> None:
        """Show (Annotate raised) or hide the Annotate and Review docks; annotation mode follows."""
        self.annotation_dock.setVisible(visible)
        self.review_dock.setVisible(visible)
        if visible:
            self.annotation_dock.raise_()
            self._size_docks()
        self._set_annotation_mode(visible)

    def toggle_dock(self, dock: QtWidgets.QDockWidget) -> None:
        """F2 / F3: open ``dock``; bring it to the front when open behind the other; close it when in front."""
        if toggle_dock(dock):
            self._size_docks()

    def _size_docks(self) -> None:
        """The first time a dock opens: see :func:`app.tool_docks.first_width`."""
        if not self._dock_sized:
            self._dock_sized = True
            self.window.resizeDocks([self.annotation_dock], [first_width(self.window.width())],
                                    QtCore.Qt.Orientation.Horizontal)

    def _set_annotation_mode(self, on: bool) -> None:
        """Clicks in the views annotate (True) or only pan (False)."""
        self.controller.enabled = bool(on)

    # ------------------------------------------------------------ actions
    def save(self) -> list[Path]:
        """Save clicks, verdicts and fixes (compare-and-swap, merged with changes on disk) and start a new journal."""
        try:
            paths = self.doc.save()
        except ConflictError as exc:
            self.last_error = str(exc)
            self.window.statusBar().showMessage(f"not saved: {exc}", 20000)
            return []
        self.window.statusBar().showMessage(f"saved {', '.join(p.name for p in paths)} in {self.root}", 5000)
        return paths

    def template_store(self) -> AnnotationStore:
        """A copy of the clicks of the frames ticked for the template (for a worker thread)."""
        return clicks_copy(self.doc.annotations, self.annotation_panel.template_frames())

    def build_template(self) -> None:
        """Solve the keypoint templates from the ticked frames in the background."""
        if not self.save():  # refused (rows changed on both sides): the status bar says which
            return
        self.runner.start("template", template_job, Path(self.session.sequence.path), self.root,
                          self.template_store(), on_done=self._on_template)

    def propagate(self) -> None:
        """Propagate the templates to every frame in the background; the views update when done."""
        self.runner.start("propagate", propagate_job, Path(self.session.sequence.path), self.root,
                          self.templates_dir, on_done=self._on_propagated)

    def run_qa(self) -> None:
        """Run QA in the background; the review panel and timeline update when done."""
        self.runner.start("qa", qa_job, Path(self.session.sequence.path), self.root, on_done=self._on_qa)

    def fill_gaps(self) -> None:
        """Fill mo-cap gaps (linear) in the displayed points, in the background."""
        self.runner.start("gap filling", gapfill_job, self.session.points3d.copy(), self.session.species,
                          on_done=self._on_gapfill)

    def reload_propagation(self) -> bool:
        """Show the workspace's propagated results (with the fixes on top); False if there are none."""
        s = self.session
        n_problems = len(s.problems)
        if not s.reload_propagation(self.root, emit=False):  # refresh_views redraws once
            self.last_error = "; ".join(s.problems[n_problems:]) or "no propagation results"
            return False
        self.fixed.forget()
        self.fixed.apply_all(self.doc.fixes)
        self.refresh_views()
        return True

    def refresh_views(self) -> None:
        """Redraw every panel from the session arrays (after ``set_bird_points(..., emit=False)``)."""
        self.session.notify_points_changed()

    def open_export(self) -> QtWidgets.QDialog:
        """Open the export dialog (not modal) on the session and this workspace."""
        from .export_dialog import ExportDialog  # lazy: ~360 ms (see the comment at the imports)

        dlg = ExportDialog(self.session, self.root, self.window)
        dlg.show()
        return dlg

    def open_species_editor(self) -> QtWidgets.QDialog:
        """Open the species editor (not modal) on the session's body plan."""
        dlg = SpeciesEditor(self.session.species, self.window)
        dlg.show()
        return dlg

    def open_wizard(self) -> QtWidgets.QWizard:
        """Open the new-recording wizard (not modal)."""
        from .recording_wizard import RecordingWizard  # lazy: ~670 ms (see the comment at the imports)

        wiz = RecordingWizard(self.window)
        wiz.show()
        return wiz

    def shutdown(self) -> None:
        """Stop jobs, detach, close the journal (unsaved edits stay in it for recovery)."""
        if self._shut:
            return
        self._shut = True
        self.poll_timer.stop()
        self.runner.shutdown()
        self.review_panel.shutdown()  # the full-resolution crop thread
        self.controller.detach()
        self.doc.close()

    # ------------------------------------------------------------ handlers
    def _on_history(self) -> None:
        h = self.doc.history
        self.undo_action.setEnabled(h.can_undo)
        self.redo_action.setEnabled(h.can_redo)
        self.undo_action.setText(f"Undo {h.undo_text}" if h.can_undo else "Undo")
        self.redo_action.setText(f"Redo {h.redo_text}" if h.can_redo else "Redo")
        self.window.setWindowModified(not h.is_clean)

    def _update_lanes(self) -> None:
        s = self.session
        frames, _, st = self.doc.annotations.arrays()
        annotated = np.zeros_like(s.annotated)
        ok = frames < s.n_frames
        annotated[frames[ok]] = st[:, ok].any(axis=(0, 3))
        s.set_lanes(annotated=annotated, verdict_kinds=self.flag_review.verdict_kinds())  # the timeline redraws

    def _on_annotation_changed(self, _c, frame: int) -> None:
        s = self.session
        if frame < s.n_frames:
            _, _, st = self.doc.annotations.arrays([frame])
            s.set_annotated_frame(frame, st[:, 0].any(axis=(0, 2)))

    def _save_now(self, name: str) -> None:
        """Save one file at once (export reads it), merged with what another process wrote meanwhile."""
        try:
            self.doc.save((name,))
        except ConflictError as exc:  # kept in the journal; Save reports it again
            self.last_error = str(exc)
            self.window.statusBar().showMessage(f"{name} not saved: {exc}", 20000)

    def _on_verdict_changed(self, frame: int, _bird: str) -> None:
        self._save_now("verdicts")
        self.session.set_lanes(verdict_kinds=self.flag_review.verdict_kinds())
        self.window.flag_strip.refresh()

    def _on_fix_changed(self, frame: int, bird: str) -> None:
        self._save_now("fixes")
        self.fixed.apply(self.doc.fixes, frame, self.session.birds.index(bird))
        if frame == self.session.playhead.frame:
            self.refresh_views()

    def _on_template(self, summary: dict) -> None:
        self.last_template = summary
        self.annotation_panel.show_template(summary)
        line = f"template: {template_headline(summary)}"
        self.job_bar.label.setText(line)  # instead of "template: done"; cleared after JOB_MESSAGE_MS

    def _on_propagated(self, summary: dict) -> None:
        self.reload_propagation()
        line = f"propagate: {propagation_headline(summary or {})}"
        self.job_bar.label.setText(line)  # instead of "propagate: done"; cleared after JOB_MESSAGE_MS

    def _on_qa(self, result: dict) -> None:
        s = self.session
        ws = s.workspace if s.workspace is not None and s.workspace.root == self.root else Workspace(
            s.sequence.path, self.root, trial=s.sequence.name)
        flags = ws.read_flags(s.birds, s.species, s.n_frames)
        s.set_flags(flags if flags is not None else s.flags)
        self.review_panel.reload()

    def _on_gapfill(self, result) -> None:
        s = self.session
        n = s.fill_points((result.method > 0) & (result.method < 255), result.points)
        self.window.statusBar().showMessage(f"gap filling: {n} point values filled", 5000)

    def _on_job_failed(self, name: str, msg: str) -> None:
        self.last_error = msg
        log.warning("%s failed: %s", name, msg)
        self.window.statusBar().showMessage(f"{name} failed: {msg.splitlines()[0]}", 15000)
