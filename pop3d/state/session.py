"""An open sequence: its data, its workspace results, the Playhead and the selection.

:class:`Session` is what the app (and headless scripts) hold while working on
one sequence. It adds no maths of its own: it picks the arrays to show
(propagated results from the workspace when they exist, else the published
ones), reads the QA flags, derives the timeline lanes and owns the single
:class:`~pop3d.state.playhead.Playhead`. Workspace files are read only through
:class:`pop3d.workspace.Workspace`; :meth:`Session.poll_workspace` (the app calls it
every second) reloads what another process (the CLI, a batch) changed on disk.

GUI-free: numpy, pandas and psygnal only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from psygnal import Signal

from ..errors import Pop3dError
from ..workspace import Workspace
from ..workspace.flags import Flags, read_flags_table
from .body_axes import body_axes
from .lanes import VERDICT_CODES, Lanes, body_gaps, session_lanes
from .playhead import Playhead
from .session_loading import TableLanding
from .table_loader import LoadState, TableLoader, prepare_loader
from .session_files import (read_predictions_or_none, read_propagation_or_none,
                            read_workspace_points)

__all__ = ["Flags", "Lanes", "Session", "read_flags_table", "read_workspace_points", "VERDICT_CODES"]

class Session(TableLanding):
    """One open sequence with the arrays the views show.

    Parameters
    ----------
    sequence : pop3d.sequence.Sequence
        The sequence as read by :func:`pop3d.read_sequence`.
    points3d : (F, B, P, 3) float64, world mm, NaN = missing, optional
        Propagated 3D points; default ``sequence.points3d``.
    points2d : (C, F, B, P, 2) float64, px, NaN = missing, optional
        Propagated 2D points per camera; default ``sequence.points2d``.
    bbox : (C, F, B, 4) float64, px (x, y, w, h), optional
        Boxes; default ``sequence.bbox``.
    flags : Flags, optional
        QA flags; default none.
    annotated : (F, B) bool, optional
        Frames with manual annotations per bird.
    verdicts : (F, B) bool, optional
        Frames with a QA verdict per bird.
    verdict_kinds : (F, B) uint8, optional
        Which verdict (:data:`VERDICT_CODES`; the last given when a frame has several), 0 = none.
    predictions : (C, F, B, K, 2) float64 px, optional
        Detector predictions per camera (NaN = none).

    Attributes
    ----------
    playhead : Playhead
        The current frame.
    problems : list of str
        Side files that were present but could not be used.
    selected_bird : int or None
        Index into ``birds``; change it with :meth:`select_bird`.
    """

    #: the selected bird changed (int or None)
    selection_changed = Signal(object)
    #: arrays, flags, annotations or verdicts changed in place: every view redraws
    data_changed = Signal()
    #: the background table load moved on (a LoadState: tables landed, finished, failed)
    tables_changed = Signal(object)

    def __init__(self, sequence, points3d=None, points2d=None, bbox=None, flags: Flags | None = None,
                 annotated=None, verdicts=None, predictions=None, workspace_root=None, verdict_kinds=None) -> None:
        self.sequence = sequence
        self.species = sequence.species
        self.birds = tuple(sequence.birds)
        self.cameras = list(sequence.cameras)
        self.points3d = np.asarray(sequence.points3d if points3d is None else points3d, float)
        self.points2d = np.asarray(sequence.points2d if points2d is None else points2d, float)
        box = sequence.bbox if bbox is None else bbox
        self.bbox = None if box is None else np.asarray(box, float)
        self.predictions = None if predictions is None else np.asarray(predictions, float)
        self.flags = Flags.empty() if flags is None else flags
        f, b = self.n_frames, len(self.birds)
        self.annotated = np.zeros((f, b), bool) if annotated is None else np.asarray(annotated, bool)
        self.verdicts = np.zeros((f, b), bool) if verdicts is None else np.asarray(verdicts, bool)
        self.verdict_kinds = self.verdicts.astype(np.uint8) if verdict_kinds is None \
            else np.asarray(verdict_kinds, np.uint8)
        self.workspace_root = None if workspace_root is None else Path(workspace_root)
        self.workspace = None if self.workspace_root is None else Workspace(
            sequence.path, self.workspace_root, trial=sequence.name)
        self.playhead = Playhead(f)
        self.problems: list[str] = []
        self.selected_bird: int | None = None
        self._axes_ref: dict[int, np.ndarray] | None = None
        self._gaps: np.ndarray | None = None  # derived from the points: forgotten whenever they may have changed
        self._points_kept = False  # True while an event that leaves the points alone is emitted
        self.loader: TableLoader | None = None  # background table load (Session.open(background=True))
        self._load_seen: LoadState | None = None
        self._edited = np.zeros((f, b), bool)  # (frame, bird) points edited while tables were loading
        self._edited_boxes = np.zeros((f, b), bool)  # boxes likewise (propagated results laid in)
        self.data_changed.connect(self._forget_derived)

    # -------------------------------------------------------------- loading
    @classmethod
    def open(cls, path, species=None, workspace=None, predictions: bool = True, background: bool = False,
             reader=None, workers: int | None = None, start_loading: bool = True) -> Session:
        """Read a sequence and whatever results its workspace holds.

        Loaded when present: propagated arrays (``<workspace>/Annotation/T.propagation.npz``,
        written by ``pop3d propagate``), QA flags (``<workspace>/QA/flags.csv``) and
        detector predictions (``<sequence>/Predictions/``). A side file that cannot be
        used is reported in :attr:`problems` and left out; the sequence itself must read.

        Parameters
        ----------
        path : str or Path
            A sequence folder (or a dataset root with one sequence).
        species : pop3d.species.Species, optional
        workspace : str or Path, optional
            The workspace folder; default ``<sequence>/POP3DAP_Data``.
        predictions : bool
            Read the detector predictions now. The app passes False and loads them in the
            background with :meth:`read_predictions` / :meth:`set_predictions` (reading DLC
            CSVs is slow), so the first frame is not kept waiting.
        background : bool
            Read only what the first frame needs now (calibration, sync, frame count, birds,
            the workspace's results and the first :data:`~pop3d.state.table_loader.HEAD_ROWS`
            rows of each table the views draw) and those tables in full on a worker thread
            (:attr:`loader`); the owner lays them in with :meth:`land_tables` (the app: from
            a timer). The propagated results are memory-mapped (pages read as the views
            touch them) and their CRC-32 is checked on that thread first: a damaged file is
            reported in :attr:`loading` (``damaged``) and :attr:`problems`. The tables the views draw: Keypoint3D and Keypoint2D unless propagated
            results replace them, BBox unless those carry boxes; never the filtered 2D. The
            sequence's arrays of the tables not read stay read-only all-NaN views
            (``points2d_filtered`` None): the steps that need them read the files. A table
            that fails to read is reported in :attr:`loading` (its ``error``), not raised.
        reader : callable, optional
            ``reader(path, max_rows=None) -> Table`` for the tables (default
            :func:`pop3d.io.csvtable.read_table`).
        workers : int, optional
            Threads that parse the tables (default one per core, at most 4).
        start_loading : bool
            Start the loader now; False: the owner calls :meth:`start_loading` (the app: once
            the first frame is drawn, so the load does not compete with it).

        Raises
        ------
        Pop3dError
            When the sequence cannot be read, or the flags file is malformed.
        """
        import pop3d

        tables = "none" if background else "all"
        seq = pop3d.read_sequence(path, species=species, tables=tables, workers=workers)
        ws = Workspace(seq.path, workspace)
        problems: list[str] = []
        flags = ws.read_flags(seq.birds, seq.species, seq.n_frames)
        checks: list | None = [] if background else None  # background: the propagation mapped, checked later
        arrays = read_propagation_or_none(ws, seq, problems, checks)
        loader = None
        if background:
            kinds = [k for k, a in zip(("keypoint3d", "keypoint2d", "bbox"), arrays) if a is None]
            loader = prepare_loader(seq, kinds, reader, workers, checks=checks if arrays[0] is not None else ())
            if start_loading:
                loader.start()
        pred = read_predictions_or_none(Path(seq.path) / "Predictions", seq, problems) if predictions else None
        session = cls(seq, *arrays, flags=flags, predictions=pred, workspace_root=ws.root)
        session.workspace = ws
        session.problems = problems
        session.loader = loader
        return session

    def poll_workspace(self) -> list[Path]:
        """Reload the workspace results another process changed on disk; returns the changed files.

        Cheap when nothing changed (a ``stat`` per file read); the app calls it every
        second, so a change made by the CLI shows within 2 s. The propagated arrays and
        the flags are reloaded (``data_changed`` emitted once); a file that no longer
        reads is reported in :attr:`problems` and the shown data stay as they were.
        """
        ws = self.workspace
        if ws is None:
            return []
        changed = ws.changed_since()
        if not changed:
            return []
        names = {p.name for p in changed}
        if ws.propagation_path.name in names:
            self.reload_propagation(emit=False)
        if ws.flags_path.name in names:
            try:
                flags = ws.read_flags(self.birds, self.species, self.n_frames)
                self.flags = Flags.empty() if flags is None else flags
            except Pop3dError as exc:
                self.problems = self.problems + [f"flags not reloaded: {exc}"]
        for p in changed:  # what was not reloaded above is taken as seen
            if p.name not in (ws.flags_path.name, ws.propagation_path.name):
                ws.note_read(p)
        self.data_changed.emit()
        return changed

    def reload_propagation(self, workspace_root=None, emit: bool = True) -> bool:
        """Lay the workspace's propagated results (``Annotation/T.propagation.npz``) onto
        the shown arrays, in place, and emit ``data_changed`` (unless ``emit=False``, for a
        caller that changes more before redrawing).

        Returns False (arrays unchanged, the reason appended to :attr:`problems`) when
        there are none or they do not fit the sequence.
        """
        root = Path(workspace_root) if workspace_root else self.workspace_root
        if root is None:
            return False
        problems: list[str] = []
        ws = self.workspace if self.workspace is not None and self.workspace.root == root else Workspace(
            self.sequence.path, root, trial=self.sequence.name)
        p3, p2, box = read_propagation_or_none(ws, self.sequence, problems)
        if p3 is None:
            self.problems = self.problems + (problems or ["no propagation results"])
            return False
        self._note_edit(slice(None), boxes=box is not None)
        self.points3d[...] = p3[: self.n_frames]
        self.points2d[...] = p2[:, : self.n_frames]
        if box is not None and self.bbox is not None:
            self.bbox[...] = box[:, : self.n_frames]
        if emit:
            self.data_changed.emit()
        return True

    # ------------------------------------------------------------ properties
    @property
    def n_frames(self) -> int:
        """F, video frames (the shortest camera when they differ)."""
        return int(self.points3d.shape[0])

    @property
    def n_cameras(self) -> int:
        """C, cameras."""
        return len(self.cameras)

    @property
    def fps(self) -> float:
        """Nominal video rate in frames/s (metadata ``fps`` or 30)."""
        meta = self.sequence.metadata or {}
        try:
            return float(meta.get("fps", 30.0))
        except (TypeError, ValueError):
            return 30.0

    def select_bird(self, bird: int | None) -> None:
        """Select a bird by index (None clears); emits ``selection_changed`` on change."""
        if bird is not None:
            bird = int(bird)
            if not 0 <= bird < len(self.birds):
                raise IndexError(f"bird index {bird} out of range 0..{len(self.birds) - 1}")
        if bird != self.selected_bird:
            self.selected_bird = bird
            self.selection_changed.emit(bird)

    def set_lanes(self, annotated=None, verdicts=None, verdict_kinds=None) -> None:
        """Replace the (F, B) bool masks of annotated frames and/or frames with a verdict.

        ``verdict_kinds`` (F, B) uint8 (:data:`VERDICT_CODES`) says which verdict; given alone,
        ``verdicts`` follows it (kind > 0). Emits ``data_changed`` once when any changed
        (the timeline's lanes redraw).
        """
        if verdict_kinds is not None and verdicts is None:
            verdicts = np.asarray(verdict_kinds) > 0
        elif verdicts is not None and verdict_kinds is None:  # kinds unknown: keep those still there
            verdicts = np.asarray(verdicts, bool).reshape(self.verdicts.shape)
            verdict_kinds = np.where(verdicts, np.maximum(self.verdict_kinds, 1), 0)
        changed = False
        for name, new, dtype in (("annotated", annotated, bool), ("verdicts", verdicts, bool),
                                 ("verdict_kinds", verdict_kinds, np.uint8)):
            if new is None:
                continue
            new = np.asarray(new, dtype).reshape(getattr(self, name).shape)
            if not np.array_equal(new, getattr(self, name)):
                setattr(self, name, new.copy())
                changed = True
        if changed:
            self._emit_points_kept()

    def set_annotated_frame(self, frame: int, row) -> None:
        """Set which birds (B,) bool have clicks in video frame ``frame``; emits ``data_changed`` on change."""
        row = np.asarray(row, bool)
        if 0 <= frame < self.n_frames and not np.array_equal(self.annotated[frame], row):
            self.annotated[frame] = row
            self._emit_points_kept()

    def set_bird_points(self, frame: int, bird: int, points3d, points2d, emit: bool = True) -> None:
        """Replace one bird's points in one frame: (P, 3) world mm and (C, P, 2) px, NaN = missing.

        Emits ``data_changed`` unless ``emit`` is False (a caller that changes many, then calls
        :meth:`notify_points_changed` once).
        """
        self._note_edit((frame, bird))
        self.points3d[frame, bird] = points3d
        self.points2d[:, frame, bird] = points2d
        if emit:
            self.data_changed.emit()

    def fill_points(self, where, points3d) -> int:
        """Replace the 3D points where ``where`` (F, B, P) bool is True by ``points3d`` (F, B, P, 3) world mm.

        The 2D points there become the projections in every camera. Returns how many
        point values changed; emits ``data_changed``.
        """
        where = np.asarray(where, bool)
        self._note_edit(where.any(axis=-1))
        self.points3d[where] = np.asarray(points3d, float)[where]
        for c, cam in enumerate(self.cameras):
            self.points2d[c][where] = cam.project(self.points3d[where])
        self.data_changed.emit()
        return int(where.sum())

    def notify_points_changed(self) -> None:
        """Say that points changed (after :meth:`set_bird_points` with ``emit=False``)."""
        self.data_changed.emit()

    def read_predictions(self, problems: list | None = None):
        """Read ``<sequence>/Predictions/`` (any thread; touches no session state).

        Returns
        -------
        (C, F, B, K, 2) float64 px or None
            None when there is no such folder or it cannot be used (reason appended to
            ``problems``).
        """
        return read_predictions_or_none(Path(self.sequence.path) / "Predictions", self.sequence,
                                 self.problems if problems is None else problems)

    def set_predictions(self, predictions) -> None:
        """Show these detector predictions, (C, F, B, K, 2) px or None; emits ``data_changed``."""
        self.predictions = None if predictions is None else np.asarray(predictions, float)
        self.data_changed.emit()

    def _forget_derived(self) -> None:
        if not self._points_kept:
            self._axes_ref = None
            self._gaps = None

    def _emit_points_kept(self) -> None:
        """Emit ``data_changed`` for a change that leaves the points alone (what is derived from them stays)."""
        self._points_kept = True
        try:
            self.data_changed.emit()
        finally:
            self._points_kept = False

    def set_flags(self, flags: Flags) -> None:
        """Replace the QA flags and emit ``data_changed``."""
        self.flags = flags
        self._emit_points_kept()

    # --------------------------------------------------------- derived data
    @property
    def flag_frames(self) -> np.ndarray:
        """(N,) int64 sorted unique frames with at least one flag."""
        return np.unique(self.flags.frame)

    def gaps(self) -> np.ndarray:
        """(F, B, NB) bool: True where a rigid body has no pose (all its points NaN).

        Kept until ``data_changed`` says the points may have changed (a new verdict, click or
        flag does not recompute it: 0.25 s at 36,000 frames x 10 birds).
        """
        if self._gaps is None:
            self._gaps = body_gaps(self.points3d, self.species)
        return self._gaps.copy()

    def lanes(self, expanded: bool = False) -> Lanes:
        """Timeline lanes, grouped per bird (:func:`pop3d.state.lanes.session_lanes`).

        Parameters
        ----------
        expanded : bool
            One flag lane per reason (True) or one lane for all flags (False).
        """
        return session_lanes(self, expanded)

    def body_axes(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Origin (B, NB, 3) world mm and rotation (B, NB, 3, 3) of every rigid body at one frame,
        NaN = missing (:func:`pop3d.state.body_axes.body_axes`)."""
        if self._axes_ref is None:
            self._axes_ref = {}
        return body_axes(self.points3d, self.species, frame, self._axes_ref)
