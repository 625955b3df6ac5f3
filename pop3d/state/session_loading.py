"""The background table load as seen from a :class:`~pop3d.state.session.Session` (a mixin).

:meth:`Session.open(..., background=True) <pop3d.state.session.Session.open>` gives the
session a :class:`~pop3d.state.table_loader.TableLoader`; these methods start and cancel it
and lay what it read into the arrays the views draw, on the thread that owns the session,
keeping what was edited meanwhile.

GUI-free: numpy only.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..io.dataset import lay_landed
from .table_loader import LoadState, TableLoader

__all__ = ["TableLanding"]


class TableLanding:
    """Session methods of the background load (the session holds ``loader``, ``_edited``,
    ``_edited_boxes``, ``_load_seen`` and the ``data_changed`` / ``tables_changed`` signals)."""

    loader: TableLoader | None
    sequence: Any
    points3d: np.ndarray
    points2d: np.ndarray
    bbox: np.ndarray | None
    _edited: np.ndarray  # (F, B) bool: points edited while loading
    _edited_boxes: np.ndarray  # (F, B) bool: boxes likewise
    _gaps: np.ndarray | None
    _axes_ref: dict | None
    _load_seen: LoadState | None
    data_changed: Any
    tables_changed: Any
    _emit_points_kept: Callable[[], None]

    @property
    def loading(self) -> LoadState | None:
        """Where the background table load stands (None: the tables were read at open)."""
        return None if self.loader is None else self.loader.state

    def land_tables(self) -> LoadState | None:
        """Lay the tables the loader has read into the arrays (call on the thread that owns the session).

        A (frame, bird) edited since the open (:meth:`set_bird_points`, :meth:`fill_points`,
        :meth:`reload_propagation`) keeps its edit. Emits ``data_changed`` when a table
        landed and ``tables_changed(LoadState)`` when anything changed; returns the state.
        """
        if self.loader is None:
            return None
        before = self._load_seen
        landed = self.loader.take()
        if landed:
            masks = {"keypoint3d": self._edited, "keypoint2d": self._edited, "bbox": self._edited_boxes}
            keep = {k: masks[k] for k, shown in self._shown_kinds().items() if shown}
            lay_landed(self.sequence, landed, self.sequence.problems, keep)
            new_3d = [la for la in landed if la.job.kind == "keypoint3d"] if self._shown_kinds()["keypoint3d"] else []
            derived = self.loader.derived.pop(new_3d[0].job.path, None) if new_3d else None
            if derived is not None and not self._edited.any():  # the worker derived them from these very points
                self._gaps, self._axes_ref = derived["gaps"], derived["axes"]
                new_3d = []
            if new_3d:
                self.data_changed.emit()
            else:  # 2D or boxes only (or 3D with its gaps and body axes derived): those stay
                self._emit_points_kept()
        state = self._load_seen = self.loader.state
        if state.finished and not (before is not None and before.finished):
            self.sequence.problems.extend(self.loader.missing())
        if state != before:
            self.tables_changed.emit(state)
        return state

    def start_loading(self) -> None:
        """Start the background load (once; :meth:`open` with ``start_loading=False``)."""
        if self.loader is not None and not self.loader.started:
            self.loader.start()

    def cancel_loading(self) -> None:
        """Stop the background load (tables already read are still laid in by :meth:`land_tables`)."""
        if self.loader is not None:
            self.loader.cancel()

    def _shown_kinds(self) -> dict[str, bool]:
        """Which tables' arrays are the ones the views draw (not replaced by propagated results)."""
        seq = self.sequence
        return {"keypoint3d": self.points3d is seq.points3d, "keypoint2d": self.points2d is seq.points2d,
                "bbox": self.bbox is seq.bbox}

    def _note_edit(self, where, boxes: bool = False) -> None:
        """(F, B) bool or (frame, bird): keep these pairs' points (and ``boxes``) when tables land later."""
        if self.loader is not None and not self.loader.state.finished:
            self._edited[where] = True
            if boxes:
                self._edited_boxes[where] = True

