"""RecordingWizard: a new recording, from videos and mo-cap to a sequence ready to annotate.

Pages (each runs the same :mod:`pop3d.calib` functions as the ``pop3d calibrate``,
``pop3d sync`` and ``pop3d mocap`` commands, in the background with progress):

1. **Recording**: the recording videos, the board views (one folder or video per
   camera, separately), the mo-cap file (Vicon CSV, C3D or raw tracking CSV), the
   marker clicks, the ChArUco board, the trial name and the dataset root.
2. **Intrinsics**: board detection in every source, with a gallery of detections
   (corners drawn), then the calibration (RMS per camera).
3. **Sync LED** (:class:`app.led_box_page.LedBoxPage`): the LED box dragged on the
   first frame of a video, or found automatically.
4. **Sync**: flashes in video and mo-cap matched in the LED box
   (:func:`pop3d.calib.ledsync.synchronise`); the sync plot is shown.
5. **Extrinsics**: click a tracked marker in a camera's frames (any number of
   frames); its mo-cap positions at those video frames give the camera pose
   (:func:`pop3d.calib.extrinsics.solve_extrinsics`).
6. **Mo-cap import**: markers assigned to birds, label swaps repaired
   (:func:`pop3d.calib.swaps.repair_swaps`), ``Raw3DTrackingData.csv`` and
   ``<bird>.mp`` templates written.
7. **Assemble** (:class:`app.assemble_page.AssemblePage`): ``pop3d assemble`` on the same
   inputs, writing the same files; "Finish" hands the sequence on to annotation.

Pages 2, 4, 5 and 6 look at single steps (detections, the sync plot, a pose from
hand clicks); the sequence is written by page 7. A failed step shows its reason on its
page; long steps run in the background with progress and Cancel (the job bar).

What each page computed is kept in :attr:`RecordingWizard.results`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from .job_runner import JobBar, JobRunner
from .pixels import cv_to_scene, scene_to_cv

__all__ = ["RecordingWizard"]


# ----- jobs (worker threads; no widgets) -------------------------------------------------
def _intrinsics_job(sources, spec, step, names):
    import cv2

    from pop3d.calib import charuco

    out = {}
    for i, (src, name) in enumerate(zip(sources, names)):
        dets, gallery, size = [], [], None
        detector = cv2.aruco.CharucoDetector(spec.board())
        for name_i, gray, size in charuco.iter_images(src, step):  # noqa: B007 (size: the last image's, used below)
            d = charuco.detect_board(gray, spec, name_i, detector)
            if d is not None:
                dets.append(d)
                if len(gallery) < 6:
                    s = 160.0 / gray.shape[1]
                    thumb = cv2.resize(gray, (160, max(int(gray.shape[0] * s), 1)), interpolation=cv2.INTER_AREA)
                    gallery.append((name_i, thumb, (d.corners_px + 0.5) * s - 0.5))
            yield (i + 0.5) / len(sources), f"{name}: {len(dets)} boards found"
        res = charuco.calibrate_intrinsics(dets, spec, size)
        out[name] = {"result": res, "gallery": gallery, "n_detections": len(dets)}
    return out


def _sync_job(video, box, mocap_path, sync_object, species, name, threshold=30.0):
    """The sync step of ``pop3d assemble`` on one video (mo-cap flashes on its period, the LED found
    when ``box`` is ``"auto"``), with what the sync plot needs."""
    from pop3d.assemble.steps import Limits, mocap_flashes, mocap_step, sync_step
    from pop3d.calib import ledsync

    yield 0.1, "reading the mo-cap"
    mi, _ = mocap_step(mocap_path, species, Limits(), sync_object or None)
    yield 0.3, "the LED in the video"
    res, signal, rep = sync_step(video, name, mi, box, Limits(), threshold)
    count = ledsync.mocap_marker_count(mi.mocap.points[:, mi.sync_columns])
    return {"result": res, "report": rep, "signal": signal, "v_on": ledsync.detect_video_flashes(signal, threshold),
            "count": count, "frames": mi.mocap.frames, "m_on": mocap_flashes(mi)[0]}


def _import_job(mocap_path, species, out_folder):
    from pop3d.calib.assign import assign_markers, build_templates, to_raw_tracking
    from pop3d.calib.importers import read_mocap
    from pop3d.calib.swaps import repair_swaps
    from pop3d.io.pipeline_files import write_marker_template, write_raw_tracking

    yield 0.1, "reading the mo-cap"
    mocap = read_mocap(mocap_path)
    assignment = assign_markers(mocap.labels, species)
    yield 0.4, "repairing label swaps"
    fixed, events, stats = repair_swaps(mocap, assignment)
    out = Path(out_folder)
    written = [write_raw_tracking(out / "Raw3DTrackingData.csv", to_raw_tracking(fixed, assignment))]
    yield 0.8, "marker templates"
    for bird, tmpl in build_templates(fixed, assignment).items():
        if tmpl:
            written.append(write_marker_template(out / f"{bird}.mp", bird, tmpl))
    return {"birds": list(assignment.birds), "events": events, "written": [str(p) for p in written],
            "unassigned": list(assignment.unassigned)}


# ----- pages --------------------------------------------------------------------------------
class _FilesPage(QtWidgets.QWizardPage):
    def __init__(self, wiz):
        super().__init__(wiz)
        self.setTitle("Recording: videos, board views, mo-cap, clicks")
        form = QtWidgets.QFormLayout(self)
        self.videos = QtWidgets.QListWidget(self)
        add = QtWidgets.QPushButton("Add recording videos (T-CamN.mp4)...", self)
        add.clicked.connect(self._add)
        self.boards = QtWidgets.QListWidget(self)
        add_boards = QtWidgets.QPushButton("Add board views (one folder or video per camera, e.g. board/Cam1)...",
                                           self)
        add_boards.clicked.connect(self._add_boards)
        self.mocap = QtWidgets.QLineEdit(self)
        self.clicks = QtWidgets.QLineEdit(self)
        self.clicks.setPlaceholderText("marker_clicks.csv: camera,frame,subject,marker,x,y")
        self.trial = QtWidgets.QLineEdit(self)
        self.trial.setPlaceholderText("SequenceS_nNN_DDMMYYYY (default: the mo-cap file's name)")
        self.out = QtWidgets.QLineEdit(str(Path.cwd() / "NewDataset"), self)
        self.squares = QtWidgets.QLineEdit("8x11", self)
        self.square_mm = QtWidgets.QDoubleSpinBox(self)
        self.square_mm.setRange(0.1, 1000)
        self.square_mm.setValue(24.0)
        self.marker_mm = QtWidgets.QDoubleSpinBox(self)
        self.marker_mm.setRange(0.1, 1000)
        self.marker_mm.setValue(18.75)
        self.dictionary = QtWidgets.QLineEdit("DICT_4X4_1000", self)
        self.legacy = QtWidgets.QCheckBox("board printed with OpenCV < 4.6 (legacy pattern)", self)
        for label, w in (("recording videos", self.videos), ("", add), ("board views", self.boards),
                         ("", add_boards), ("mo-cap file", self.mocap), ("marker clicks", self.clicks),
                         ("trial", self.trial), ("dataset root (output)", self.out), ("board squares", self.squares),
                         ("square mm", self.square_mm), ("marker mm", self.marker_mm),
                         ("dictionary", self.dictionary), ("", self.legacy)):
            form.addRow(label, w)

    def _add(self):
        files, _ = QtWidgets.QFileDialog.getOpenFileNames(self, "Videos", "", "Video (*.mp4 *.mov *.avi);;All (*)")
        for f in files:
            self.videos.addItem(f)

    def _add_boards(self):
        folder = QtWidgets.QFileDialog.getExistingDirectory(self, "Board views of one camera")
        if folder:
            self.boards.addItem(folder)

    def sources(self) -> list[str]:
        """The recording videos."""
        return [self.videos.item(i).text() for i in range(self.videos.count())]

    def board_sources(self) -> list[str]:
        """The board views, one folder (or video) per camera."""
        return [self.boards.item(i).text() for i in range(self.boards.count())]

    def raw_trial(self):
        """The inputs as a :class:`pop3d.assemble.RawTrial` (cameras from the file names)."""
        from pop3d.assemble.inputs import _camera_of, raw_trial_from
        from pop3d.errors import Pop3dError

        boards = {}
        for b in self.board_sources():
            cam = _camera_of(Path(b))
            if cam is None:
                raise Pop3dError(f"{b}: the board views' path names no camera (e.g. board/Cam2)")
            boards[cam] = Path(b)
        raw = raw_trial_from(self.sources(), Path("."), self.mocap.text().strip(), self.clicks.text().strip() or None,
                             boards=boards)
        if not self.trial.text().strip():
            self.trial.setText(raw.mocap.stem)
        return raw

    def spec(self):
        from pop3d.calib.charuco import BoardSpec, parse_squares

        sx, sy = parse_squares(self.squares.text())
        return BoardSpec(sx, sy, self.square_mm.value(), self.marker_mm.value(), self.dictionary.text().strip(),
                         self.legacy.isChecked())


class _IntrinsicsPage(QtWidgets.QWizardPage):
    def __init__(self, wiz):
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

    def run(self):
        from pop3d.assemble.inputs import _camera_of

        p = self.wiz.files
        names = [_camera_of(Path(b)) or f"Cam{i + 1}" for i, b in enumerate(p.board_sources())]
        self.wiz.runner.start("intrinsics", _intrinsics_job, p.board_sources(), p.spec(), self.step.value(), names,
                              on_done=self.show_results)

    def show_results(self, out: dict):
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


class _SyncPage(QtWidgets.QWizardPage):
    def __init__(self, wiz):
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

    def run(self):
        video = self.wiz.files.sources()[self.camera.value() - 1]
        box = self.wiz.led.box_for(f"Cam{self.camera.value()}")
        from pop3d.species import default_species

        self.summary.setText("")
        self.wiz.runner.start("sync", _sync_job, video, box, self.wiz.files.mocap.text(),
                              self.sync_object.text().strip(), self.wiz.species or default_species(),
                              f"Cam{self.camera.value()}", on_done=self.show_results)

    def show_error(self, message: str) -> None:
        """A failed sync: the reason on the page."""
        self.summary.setText(f"<span style='color:#c00'>{message.splitlines()[0]}</span>")

    def show_results(self, out: dict):
        import tempfile

        from pop3d.calib.plots import plot_sync

        self.wiz.results.setdefault("sync", {})[self.camera.value()] = out
        res = out["result"]
        rep = out["report"]
        self.summary.setText("\n".join([rep.line()] + [f"warning: {w}" for w in rep.warnings]))
        png = Path(tempfile.mkdtemp()) / "sync.png"
        plot_sync(res, out["signal"], out["v_on"], out["count"], out["frames"], out["m_on"], png)
        self.plot.setPixmap(QtGui.QPixmap(str(png)).scaledToWidth(700))


class _ExtrinsicsPage(QtWidgets.QWizardPage):
    """Click one tracked marker in a camera's frames; solve the camera pose from the mo-cap."""

    def __init__(self, wiz):
        super().__init__(wiz)
        self.wiz = wiz
        self.setTitle("Extrinsics: click a tracked marker")
        self.clicks: dict[int, np.ndarray] = {}  # video frame -> (2,) px
        lay = QtWidgets.QVBoxLayout(self)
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
        lay.addLayout(row)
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

    def load_frame(self):
        srcs = self.wiz.files.sources()
        if not srcs:
            return
        try:
            from pop3d.video.reader import VideoReader

            img = VideoReader(srcs[self.camera.value() - 1]).read(self.frame.value())
        except Exception as exc:  # not a video (an image folder) or past the end: say so
            self.result.setText(f"cannot show frame {self.frame.value()}: {exc}")
            return
        self.image.setImage(img, autoLevels=False, levels=(0, 255))

    def add_click(self, frame: int, xy_px) -> None:
        """Record the marker at ``xy_px`` (OpenCV px) in video frame ``frame``."""
        self.clicks[int(frame)] = np.asarray(xy_px, float)
        pts = cv_to_scene(np.array(list(self.clicks.values())).reshape(-1, 2))
        self.dots.setData(pos=pts)

    def _on_click(self, ev):
        p = self.vb.mapSceneToView(ev.scenePos())
        self.add_click(self.frame.value(), scene_to_cv(np.array([p.x(), p.y()])))

    def solve(self):
        from pop3d.calib import extrinsics
        from pop3d.calib.importers import read_mocap

        cam_i = self.camera.value()
        intr = self.wiz.results.get("intrinsics", {}).get(f"Cam{cam_i}")
        sync = self.wiz.results.get("sync", {}).get(cam_i)
        if intr is None or sync is None or len(self.clicks) < 6:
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


class _ImportPage(QtWidgets.QWizardPage):
    def __init__(self, wiz):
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

    def run(self):
        from pop3d.species import default_species

        from pop3d.io.pipeline_files import raw_tracking_path

        out = raw_tracking_path(self.wiz.files.out.text()).parent
        self.wiz.runner.start("mo-cap import", _import_job, self.wiz.files.mocap.text(),
                              self.wiz.species or default_species(), out, on_done=self.show_results)

    def show_results(self, out: dict):
        self.wiz.results["import"] = out
        lines = [f"birds: {', '.join(out['birds'])}", f"label swaps repaired: {len(out['events'])}"]
        lines += [str(e) for e in out["events"][:50]]
        if out["unassigned"]:
            lines.append("not assigned: " + ", ".join(out["unassigned"]))
        lines += [f"wrote {p}" for p in out["written"]]
        self.report.setPlainText("\n".join(lines))


class RecordingWizard(QtWidgets.QWizard):
    """The new-recording wizard (see the module docstring).

    Signals
    -------
    sequence_ready(str)
        Finish was pressed: the output sequence folder, to open for annotation.
    """

    sequence_ready = QtCore.Signal(str)

    def __init__(self, parent=None, species=None) -> None:
        super().__init__(parent)
        self.setWindowTitle("New recording")
        self.resize(960, 760)
        self.species = species
        self.results: dict = {}
        self.runner = JobRunner(self)
        from .assemble_page import AssemblePage
        from .led_box_page import LedBoxPage

        self.files = _FilesPage(self)
        self.intrinsics = _IntrinsicsPage(self)
        self.led = LedBoxPage(self)
        self.sync = _SyncPage(self)
        self.extrinsics = _ExtrinsicsPage(self)
        self.mocap_import = _ImportPage(self)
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

    def _on_finished(self, ok) -> None:
        res = self.assemble.result
        if ok and res is not None:
            self.sequence_ready.emit(str(res.seq_dir))
