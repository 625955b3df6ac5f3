"""RecordingFilesPage: the recording wizard's first page, the inputs of a new recording.

The recording videos, the board views (one folder or video per camera), the mo-cap
file (Vicon CSV, C3D or raw tracking CSV), the marker clicks, the ChArUco board,
the trial name and the dataset root. The later pages read them from here.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from PySide6 import QtWidgets

from pop3d.assemble import RawTrial
from pop3d.assemble.inputs import _camera_of, raw_trial_from
from pop3d.calib.charuco import BoardSpec, parse_squares
from pop3d.errors import Pop3dError

if TYPE_CHECKING:
    from .recording_wizard import RecordingWizard

__all__ = ["RecordingFilesPage"]


class RecordingFilesPage(QtWidgets.QWizardPage):
    """Page 1 of :class:`~app.recording_wizard.RecordingWizard`: videos, board views, mo-cap, clicks, board."""

    def __init__(self, wiz: RecordingWizard) -> None:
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
        self._board_fields()
        for label, w in (("recording videos", self.videos), ("", add), ("board views", self.boards),
                         ("", add_boards), ("mo-cap file", self.mocap), ("marker clicks", self.clicks),
                         ("trial", self.trial), ("dataset root (output)", self.out), ("board squares", self.squares),
                         ("square mm", self.square_mm), ("marker mm", self.marker_mm),
                         ("dictionary", self.dictionary), ("", self.legacy)):
            form.addRow(label, w)

    def _board_fields(self) -> None:
        """The ChArUco board: squares, square and marker size (mm), dictionary, legacy pattern."""
        self.squares = QtWidgets.QLineEdit("8x11", self)
        self.square_mm = QtWidgets.QDoubleSpinBox(self)
        self.square_mm.setRange(0.1, 1000)
        self.square_mm.setValue(24.0)
        self.marker_mm = QtWidgets.QDoubleSpinBox(self)
        self.marker_mm.setRange(0.1, 1000)
        self.marker_mm.setValue(18.75)
        self.dictionary = QtWidgets.QLineEdit("DICT_4X4_1000", self)
        self.legacy = QtWidgets.QCheckBox("board printed with OpenCV < 4.6 (legacy pattern)", self)

    def _add(self) -> None:
        files, _ = QtWidgets.QFileDialog.getOpenFileNames(self, "Videos", "", "Video (*.mp4 *.mov *.avi);;All (*)")
        for f in files:
            self.videos.addItem(f)

    def _add_boards(self) -> None:
        folder = QtWidgets.QFileDialog.getExistingDirectory(self, "Board views of one camera")
        if folder:
            self.boards.addItem(folder)

    def sources(self) -> list[str]:
        """The recording videos."""
        return [self.videos.item(i).text() for i in range(self.videos.count())]

    def board_sources(self) -> list[str]:
        """The board views, one folder (or video) per camera."""
        return [self.boards.item(i).text() for i in range(self.boards.count())]

    def board_cameras(self) -> list[str]:
        """The camera of each board view, from its path (``CamN`` by position when the path names none)."""
        return [_camera_of(Path(b)) or f"Cam{i + 1}" for i, b in enumerate(self.board_sources())]

    def raw_trial(self) -> RawTrial:
        """The inputs as a :class:`pop3d.assemble.RawTrial` (cameras from the file names)."""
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

    def spec(self) -> BoardSpec:
        """The ChArUco board of the fields."""
        sx, sy = parse_squares(self.squares.text())
        return BoardSpec(sx, sy, self.square_mm.value(), self.marker_mm.value(), self.dictionary.text().strip(),
                         self.legacy.isChecked())
