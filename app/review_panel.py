"""ReviewPanel: the QA flags as a list, annotation vs prediction side by side, and verdicts.

* The list has one row per flag (``QA/flags.csv``: frame, bird, body part,
  reason, score) and the verdict given to its (frame, bird, body part); filter
  by bird, reason and minimum score. Selecting a row jumps there (frame and bird).
* Side by side, for one camera (:class:`~app.review_crop.ReviewCrops`): the bird
  with the propagated keypoints (left) and with the detector's predictions
  (right), zoomable. The playback (proxy) frame is shown at once; the crop of
  the ORIGINAL video at full resolution replaces it when decoded
  (:class:`pop3d.video.crops.CropPrefetcher`, a background thread), and the
  crops of the next flags are prefetched, so arriving at one shows it at once.
* Verdict buttons (keys A / R / X): accept, reject, fix. *Fix* stores the
  3D keypoints triangulated from the clicks made in this frame
  (:mod:`pop3d.review.fixes`, applied on top of every later propagation)
  together with the verdict, as one undo step. Verdicts are written to
  ``QA/verdicts.csv`` at once (``pop3d export`` honours rejections).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from pop3d.review.fixes import SetFix
from pop3d.annotation.live import live_triangulation
from pop3d.review.verdicts import SetVerdict

from .colors import bird_color
from .flag_table import FlagTable
from .review_crop import ReviewCrops

# pop3d.video.crops is imported where a crop is made: it imports av (~125-200 ms on top of the window's
# modules, benchmarks/bench_app_imports.py), which a session without videos never needs.

if TYPE_CHECKING:
    from pop3d.review.document import EditDocument

    from .annotation_tools import AnnotationTools


__all__ = ["VERDICT_COLUMN", "ReviewPanel"]

_COLS = ["frame", "bird", "body part", "verdict", "reason", "score"]
VERDICT_COLUMN = 3
#: flags ahead (and behind) of the selected one whose full-resolution crops are prefetched
PREFETCH_AHEAD, PREFETCH_BEHIND = 3, 1


class ReviewPanel(QtWidgets.QWidget):
    """The review dock's contents.

    Parameters
    ----------
    tools : app.annotation_tools.AnnotationTools

    Attributes
    ----------
    side : ReviewCrops
    crops : pop3d.video.crops.CropPrefetcher or None
        Full-resolution crops of the original videos (made on the first selected flag).
    """

    _crop_ready = QtCore.Signal(object)  # Crop, from the prefetch thread
    _crop_failed = QtCore.Signal(int, int, str)  # camera, frame, message, from the prefetch thread

    def __init__(self, tools: AnnotationTools, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.tools = tools
        self.window = tools.window
        self.session = tools.window.session
        self.rows = np.zeros(0, np.int64)  # indices into session.flags of the listed rows
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(self._build_filters())
        self.table = FlagTable(_COLS, self)  # cells made when shown: fast for any number of flags
        self.table.currentCellChanged.connect(lambda r, *_: self._on_row(r))
        lay.addWidget(self.table, 3)
        cam_row = QtWidgets.QHBoxLayout()
        self.camera_box = QtWidgets.QComboBox(self)
        self.camera_box.addItems([c.name or f"camera {i + 1}" for i, c in enumerate(self.session.cameras)])
        self.camera_box.currentIndexChanged.connect(lambda _i: self._on_camera())
        cam_row.addWidget(QtWidgets.QLabel("camera", self))
        cam_row.addWidget(self.camera_box, 1)
        lay.addLayout(cam_row)
        self.side = ReviewCrops(self)
        lay.addWidget(self.side, 2)
        self.crops = None
        self._no_videos = False
        self._crop_ready.connect(self._on_crop, QtCore.Qt.ConnectionType.QueuedConnection)
        self._crop_failed.connect(self._on_crop_failed, QtCore.Qt.ConnectionType.QueuedConnection)
        lay.addLayout(self._build_verdicts())
        self.message = QtWidgets.QLabel("", self)
        self.message.setWordWrap(True)
        lay.addWidget(self.message)
        self.session.data_changed.connect(self._on_data_changed)
        for v in self.window.grid.views:
            v.shown.connect(lambda cam, frame: self.update_side_by_side() if cam == self.camera else None)
        self.reload()

    @property
    def doc(self) -> EditDocument:
        """The edit document (the tools' current one)."""
        return self.tools.doc

    # ------------------------------------------------------------ building
    def _build_filters(self):
        row = QtWidgets.QHBoxLayout()
        self.bird_filter = QtWidgets.QComboBox(self)
        self.reason_filter = QtWidgets.QComboBox(self)
        self.score_filter = QtWidgets.QDoubleSpinBox(self)
        self.score_filter.setRange(-1e9, 1e9)
        self.score_filter.setDecimals(2)
        self.score_filter.setValue(-1e9)
        self.score_filter.setSpecialValueText("any score")
        for w in (self.bird_filter, self.reason_filter):
            w.currentIndexChanged.connect(lambda _i: self.apply_filter())
        self.score_filter.valueChanged.connect(lambda _v: self.apply_filter())
        for label, w in (("bird", self.bird_filter), ("reason", self.reason_filter), ("score >=", self.score_filter)):
            row.addWidget(QtWidgets.QLabel(label, self))
            row.addWidget(w, 1)
        return row

    def _build_verdicts(self):
        row = QtWidgets.QHBoxLayout()
        self.buttons = {}
        for v, text in (("accept", "Accept (A)"), ("reject", "Reject (R)"), ("fix", "Fix from clicks (X)"),
                        (None, "Clear")):
            b = QtWidgets.QPushButton(text, self)
            b.clicked.connect(lambda _=False, v=v: self.give_verdict(v))
            row.addWidget(b)
            self.buttons[v] = b
        return row

    # ------------------------------------------------------------ listing
    @property
    def camera(self) -> int:
        """Camera shown side by side."""
        return max(self.camera_box.currentIndex(), 0)

    def reload(self) -> None:
        """Rebuild the filter choices from the session's flags and list them."""
        fl = self.session.flags
        for box, items in ((self.bird_filter, ["all birds"] + list(self.session.birds)),
                           (self.reason_filter, ["all reasons"] + list(fl.reasons))):
            cur = box.currentText()
            box.blockSignals(True)
            box.clear()
            box.addItems(items)
            box.setCurrentIndex(max(box.findText(cur), 0))
            box.blockSignals(False)
        self.apply_filter()

    def apply_filter(self) -> None:
        """List the flags that pass the bird, reason and score filters (sorted by frame)."""
        fl = self.session.flags
        keep = np.ones(len(fl), bool)
        if self.bird_filter.currentIndex() > 0:
            keep &= fl.bird == self.bird_filter.currentIndex() - 1
        if self.reason_filter.currentIndex() > 0:
            keep &= fl.reason == self.reason_filter.currentText()
        if self.score_filter.value() > self.score_filter.minimum():
            keep &= np.nan_to_num(fl.score, nan=-np.inf) >= self.score_filter.value()
        idx = np.flatnonzero(keep)
        self.rows = idx[np.lexsort((fl.bird[idx], fl.frame[idx]))]
        self._fill()
        self.refresh_verdicts()

    def _fill(self) -> None:
        """List ``self.rows``; the table asks :meth:`_cell` for the rows on screen only."""
        fl = self.session.flags
        parts = ["all"] + [b.prefix or "all" for b in self.session.species.bodies]
        cols = (fl.frame[self.rows].astype(str), np.asarray(self.session.birds, object)[fl.bird[self.rows]],
                np.asarray(parts, object)[fl.body[self.rows] + 1], None, fl.reason[self.rows].astype(str),
                np.array([f"{v:.3g}" if np.isfinite(v) else "" for v in fl.score[self.rows]], object))
        self._columns = cols
        self.table.set_rows(len(self.rows), self._cell)

    def _cell(self, r: int, c: int) -> str:
        if c == VERDICT_COLUMN:
            got = self.doc.verdicts.get(*self.key(r))
            return "" if got is None else got[0]
        return str(self._columns[c][r])

    def _part(self, i: int) -> str:
        body = int(self.session.flags.body[i])
        return "" if body < 0 else self.session.species.bodies[body].prefix

    def key(self, r: int | None = None) -> tuple[int, str, str] | None:
        """(frame, bird name, body part) of a listed row (default: the selected one), or None."""
        r = self.table.currentRow() if r is None else r
        if not 0 <= r < len(self.rows):
            return None
        i = self.rows[r]
        fl = self.session.flags
        return int(fl.frame[i]), self.session.birds[fl.bird[i]], self._part(i)

    def refresh_verdicts(self) -> None:
        """Show the current verdict of every listed row (the rows on screen are asked again)."""
        self.table.refresh_column(VERDICT_COLUMN)

    def select_row(self, r: int) -> None:
        """Select a listed row (jumps to its frame and bird)."""
        self.table.setCurrentCell(r, 0)

    # ------------------------------------------------------------ verdicts
    def give_verdict(self, verdict: str | None) -> bool:
        """Record ``verdict`` (accept / reject / fix, None clears) for the selected row; undoable."""
        key = self.key()
        if key is None:
            self.message.setText("select a flagged frame first")
            return False
        frame, bird, part = key
        edits = self.doc.edits
        if verdict != "fix":
            edits.push(SetVerdict(self.doc.verdicts, frame, bird, part, verdict))
            self.message.setText(f"{verdict or 'cleared'}: frame {frame} {bird} {part or 'all'}")
            return True
        fixes = self._fix_points(frame, bird, part)
        if not fixes:
            self.message.setText("fix: click the wrong keypoints in at least two views of this frame first")
            return False
        with edits.group(f"fix frame {frame} {bird} {part or 'all'}"):
            for kp, X in fixes:
                edits.push(SetFix(self.doc.fixes, frame, bird, kp, X))
            edits.push(SetVerdict(self.doc.verdicts, frame, bird, part, "fix",
                                  note=f"{len(fixes)} keypoints fixed from clicks"))
        self.message.setText(f"fixed {', '.join(k for k, _ in fixes)} at frame {frame}")
        return True

    def _fix_points(self, frame: int, bird: str, part: str) -> list:
        live = live_triangulation(self.doc.annotations, frame, self.session.cameras)
        b = self.session.birds.index(bird)
        sp = self.session.species
        out = []
        for k, kp in enumerate(sp.keypoints):
            if part and part not in (kp.body, kp.name):
                continue
            X = live.points[b, k]
            if np.isfinite(X).all():
                out.append((kp.name, X))
        return out

    # ------------------------------------------------------------ handlers
    def _on_row(self, r: int) -> None:
        key = self.key(r)
        if key is None:
            return
        frame, bird, _ = key
        b = self.session.birds.index(bird)
        self.session.select_bird(b)  # the one selected bird: views, 3D panel, annotation
        self.session.playhead.frame = frame
        self.update_side_by_side()
        if self.isVisible() and self._prefetcher() is not None:
            self.crops.prefetch(self.prefetch_plan())

    def _on_camera(self) -> None:
        self.update_side_by_side()
        if self.crops is not None:
            self.crops.prefetch(self.prefetch_plan())

    def update_side_by_side(self) -> None:
        """Redraw the two crops for the selected row in the chosen camera.

        The full-resolution crop is shown when cached, else the playback frame, and the
        crop is asked for (it replaces the proxy when it arrives).
        """
        key = self.key()
        if key is None or not self.isVisible():  # hidden: nothing to decode (showEvent redraws)
            return
        frame, bird, _ = key
        s, c = self.session, self.camera
        b = s.birds.index(bird)
        box = self._box(c, frame, b)
        crop = failed = None
        if box is not None and self._prefetcher() is not None and self.crops.videos[c] is not None:
            from pop3d.video.crops import crop_key  # lazy: needs av (see the module's imports)

            crop = self.crops.request(c, frame, box)
            failed = self.crops.errors.get(crop_key(c, frame, box))
        view = self.window.grid.views[c]
        image = view.image if view.shown_frame == frame else None
        kp = s.species.keypoint_point_index
        ann = s.points2d[c, frame, b, kp] if frame < s.n_frames else None
        pred = None if s.predictions is None else s.predictions[c, frame, b]
        self.side.show_crop((c, frame, None if box is None else tuple(box)), s.cameras[c].size, box,
                            ann, pred, bird_color(b), crop=crop, proxy_image=image,
                            failed=None if failed is None else str(failed))

    def prefetch_plan(self) -> list[tuple[int, int, np.ndarray]]:
        """(camera, frame, box) crops worth decoding now, most wanted first.

        The next flags in the list in the chosen camera, then the selected flag's other
        cameras, then the next flags' other cameras, then the previous flag.
        """
        r = self.table.currentRow()
        if not 0 <= r < len(self.rows):
            return []
        ahead = [self.key(i) for i in range(r + 1, min(r + 1 + PREFETCH_AHEAD, len(self.rows)))]
        behind = [self.key(i) for i in range(max(r - PREFETCH_BEHIND, 0), r)]
        cams = [self.camera] + [c for c in range(self.session.n_cameras) if c != self.camera]
        order = ([(k, cams[0]) for k in ahead] + [(self.key(r), c) for c in cams[1:]]
                 + [(k, c) for k in ahead for c in cams[1:]] + [(k, c) for k in behind for c in cams])
        out = []
        for (frame, bird, _), c in order:
            box = self._box(c, frame, self.session.birds.index(bird))
            if box is not None:
                out.append((c, frame, box))
        return out

    def _box(self, c: int, frame: int, b: int):
        s = self.session
        if s.bbox is None or frame >= s.n_frames:
            return None
        box = np.asarray(s.bbox[c, frame, b], float)
        return box if np.isfinite(box).all() and (box[2:] > 0).all() else None

    def _prefetcher(self):
        """The crop prefetcher over the cameras' original videos (made on first use)."""
        if self.crops is None and not self._no_videos:
            videos = []
            for src in self.window.sources:
                path = None if src is None else (src.original or src.path)
                videos.append(path if path is not None and Path(path).exists() else None)
            if not any(v is not None for v in videos):
                self._no_videos = True  # asked on every redraw: look once
                return None
            from pop3d.video.crops import CropPrefetcher  # lazy: needs av (see the module's imports)

            self.crops = CropPrefetcher(videos, on_crop=self._crop_ready.emit, threads="auto",
                                        on_error=lambda c, f, e: self._crop_failed.emit(c, f, str(e)))
        return self.crops

    def _on_crop(self, crop) -> None:
        from pop3d.video.crops import crop_key  # lazy: needs av (see the module's imports)

        shown = self.side.shown_key
        if shown is not None and shown[2] is not None and crop.key == crop_key(*shown):
            self.update_side_by_side()

    def _on_crop_failed(self, camera: int, frame: int, _message: str) -> None:
        shown = self.side.shown_key
        if shown is not None and shown[:2] == (camera, frame):
            self.update_side_by_side()  # says why instead of "loading"

    def shutdown(self) -> None:
        """Stop the crop thread (before the window closes its videos)."""
        if self.crops is not None:
            self.crops.on_crop = self.crops.on_error = None
            self.crops.close()

    def showEvent(self, event: QtGui.QShowEvent) -> None:  # noqa: N802 (Qt override)
        super().showEvent(event)
        QtCore.QTimer.singleShot(0, self.update_side_by_side)

    def _on_data_changed(self) -> None:
        self.update_side_by_side()
