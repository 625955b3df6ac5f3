"""SpeciesEditor: a new body plan (rigid bodies, markers, keypoints, skeleton, colours, left/right pairs).

Annotating a new species starts here. The editor is a dialog of four tables:

* bodies: name, prefix, markers (comma separated, at least 3);
* keypoints (1 to 30): name (with the body prefix, e.g. ``hd_beak``), body prefix, colour
  (``#rrggbb``; double click picks one; a new row gets a colour far from the others and
  from the birds' identity colours); table order = annotation order (keys 1-9, then the list);
* skeleton edges and left/right pairs: two point names per row.

*Check* lists every problem in the dialog, by table and row (:meth:`SpeciesEditor.problems`),
then the checks of :func:`pop3d.species.read_species`; nothing is raised into Qt.
:meth:`SpeciesEditor.species` builds the checked :class:`pop3d.species.Species`; *Save*
writes it with :func:`pop3d.species.write_species` (atomic TOML) only when it is valid.
The ``add_*`` methods fill the tables as a user does (scripts, tests).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable
from pathlib import Path

from PySide6 import QtGui, QtWidgets

from pop3d.errors import Pop3dError
from pop3d.species import (
    MAX_KEYPOINTS,
    MIN_MARKERS,
    Keypoint,
    RigidBody,
    Species,
    read_species,
    write_species,
)

from .colors import next_keypoint_colour

__all__ = ["SpeciesEditor"]


def _table(headers, rows, parent) -> QtWidgets.QTableWidget:
    t = QtWidgets.QTableWidget(len(rows), len(headers), parent)
    t.setHorizontalHeaderLabels(headers)
    t.horizontalHeader().setStretchLastSection(True)
    for r, row in enumerate(rows):
        for c, v in enumerate(row):
            t.setItem(r, c, QtWidgets.QTableWidgetItem(str(v)))
    return t


def _rows(t: QtWidgets.QTableWidget) -> list[list[str]]:
    out = []
    for r in range(t.rowCount()):
        vals = [(t.item(r, c).text().strip() if t.item(r, c) else "") for c in range(t.columnCount())]
        if any(vals):
            out.append(vals)
    return out


def _show_colour(item: QtWidgets.QTableWidgetItem) -> None:
    """Paint a colour cell in its colour (a swatch), text readable on it."""
    col = QtGui.QColor(item.text())
    if col.isValid():
        item.setBackground(col)
        item.setForeground(QtGui.QColor("black" if col.lightness() > 120 else "white"))


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


class SpeciesEditor(QtWidgets.QDialog):
    """Edit a species and save it as TOML.

    Parameters
    ----------
    species : pop3d.species.Species, optional
        The starting point (e.g. the pigeon); empty tables without one.
    parent : QWidget, optional
    """

    def __init__(self, species: Species | None = None, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        species = species or Species("new_species", (), ())
        self.setWindowTitle("Species editor")
        self.resize(760, 640)
        self.saved_path: Path | None = None
        lay = QtWidgets.QVBoxLayout(self)
        name_row = QtWidgets.QHBoxLayout()
        self.name_edit = QtWidgets.QLineEdit(species.name, self)
        name_row.addWidget(QtWidgets.QLabel("name", self))
        name_row.addWidget(self.name_edit, 1)
        lay.addLayout(name_row)
        self.bodies = _table(["name", "prefix", "markers"],
                             [(b.name, b.prefix, ", ".join(b.markers)) for b in species.bodies], self)
        self.keypoints = _table(["name", "body", "colour"],
                                [(k.name, k.body, k.color) for k in species.keypoints], self)
        self.keypoints.cellDoubleClicked.connect(self._pick_colour)
        for r in range(self.keypoints.rowCount()):
            _show_colour(self.keypoints.item(r, 2))
        self.skeleton = _table(["from", "to"], [list(e) for e in species.skeleton], self)
        self.pairs = _table(["left", "right"], [list(e) for e in species.flip_pairs], self)
        tabs = QtWidgets.QTabWidget(self)
        for title, t in (("Rigid bodies", self.bodies), ("Keypoints", self.keypoints),
                         ("Skeleton", self.skeleton), ("Left/right pairs", self.pairs)):
            tabs.addTab(self._table_page(t, tabs), title)
        lay.addWidget(tabs, 1)
        self.message = QtWidgets.QLabel("", self)
        self.message.setWordWrap(True)
        lay.addWidget(self.message)
        buttons = QtWidgets.QHBoxLayout()
        for text, fn in (("Check", self.check), ("Open...", self._open), ("Save as...", self._save_as),
                         ("Close", self.close)):
            b = QtWidgets.QPushButton(text, self)
            b.clicked.connect(lambda _=False, fn=fn: fn())
            buttons.addWidget(b)
        lay.addLayout(buttons)

    def _table_page(self, t: QtWidgets.QTableWidget, tabs: QtWidgets.QTabWidget) -> QtWidgets.QWidget:
        """A tab page: table ``t`` with Add row, Remove row, Up and Down buttons under it."""
        page = QtWidgets.QWidget(tabs)
        pl = QtWidgets.QVBoxLayout(page)
        pl.addWidget(t)
        row = QtWidgets.QHBoxLayout()
        for text, fn in (("Add row", lambda _=False, t=t: self._add_row(t)),
                         ("Remove row", lambda _=False, t=t: t.removeRow(max(t.currentRow(), 0))),
                         ("Up", lambda _=False, t=t: self._move(t, -1)),
                         ("Down", lambda _=False, t=t: self._move(t, 1))):
            b = QtWidgets.QPushButton(text, page)
            b.clicked.connect(fn)
            row.addWidget(b)
        pl.addLayout(row)
        return page

    # ------------------------------------------------------- filling in
    def add_body(self, name: str, prefix: str, markers: Iterable[str]) -> None:
        """Append a rigid body row (``markers``: names, at least 3)."""
        self._append(self.bodies, [name, prefix, ", ".join(markers)])

    def add_keypoint(self, name: str, body: str, colour: str | None = None) -> None:
        """Append a keypoint row (annotation order); without ``colour`` one is suggested."""
        self._append(self.keypoints, [name, body, colour or self._suggest_colour()])

    def add_edge(self, a: str, b: str) -> None:
        """Append a skeleton edge between two point names."""
        self._append(self.skeleton, [a, b])

    def add_pair(self, left: str, right: str) -> None:
        """Append a left/right pair of point names."""
        self._append(self.pairs, [left, right])

    # ----------------------------------------------------------- model
    def problems(self) -> list[str]:
        """Everything wrong with the tables, by table and row (empty when the plan is valid)."""
        out = self._table_problems()
        if not out:
            try:
                self.species()
            except (Pop3dError, ValueError) as exc:
                out.append(str(exc))
        return out

    def _table_problems(self) -> list[str]:
        out, prefixes = [], []
        for r, (name, prefix, markers) in enumerate(_rows(self.bodies), 1):
            ms = [m for m in (m.strip() for m in markers.split(",")) if m]
            if not name or not prefix:
                out.append(f"Rigid bodies row {r}: needs a name and a prefix")
            if len(ms) < MIN_MARKERS:
                out.append(f"Rigid bodies row {r} ({name or '?'}): {len(ms)} markers, a rigid body needs "
                           f"at least {MIN_MARKERS}")
            prefixes.append(prefix)
        if not prefixes:
            out.append("Rigid bodies: add at least one body")
        kps = _rows(self.keypoints)
        if not kps:
            out.append("Keypoints: add at least one keypoint")
        if len(kps) > MAX_KEYPOINTS:
            out.append(f"Keypoints: {len(kps)} rows, at most {MAX_KEYPOINTS}")
        for r, (name, body, colour) in enumerate(kps, 1):
            if not name:
                out.append(f"Keypoints row {r}: needs a name")
            if body not in prefixes:
                out.append(f"Keypoints row {r} ({name or '?'}): body {body!r} is not one of {prefixes}")
            if colour and not QtGui.QColor.isValidColorName(colour):
                out.append(f"Keypoints row {r} ({name or '?'}): colour {colour!r} is not #rrggbb")
        points = {m.strip() for *_, ms in _rows(self.bodies) for m in ms.split(",")} | {k[0] for k in kps}
        for title, t in (("Skeleton", self.skeleton), ("Left/right pairs", self.pairs)):
            for r, row in enumerate(_rows(t), 1):
                bad = [n for n in row if n not in points]
                if bad or len(set(row)) < 2:
                    out.append(f"{title} row {r}: {', '.join(bad) or row[0]} "
                               f"{'is not a point of the plan' if bad else 'twice'}")
        return out

    def species(self) -> Species:
        """The species in the tables, checked (SpeciesError / Pop3dError naming the problem)."""
        bodies = tuple(RigidBody(n, p, tuple(m.strip() for m in ms.split(",") if m.strip()))
                       for n, p, ms in _rows(self.bodies))
        kps = tuple(Keypoint(n, b, c or "#ffffff") for n, b, c in _rows(self.keypoints))
        sk = tuple(tuple(r) for r in _rows(self.skeleton))
        fp = tuple(tuple(r) for r in _rows(self.pairs))
        sp = Species(self.name_edit.text().strip(), bodies, kps, sk, fp)
        with tempfile.TemporaryDirectory() as tmp:  # the reader's checks, exactly
            return read_species(write_species(sp, Path(tmp) / "species.toml"))

    def check(self) -> bool:
        """Check the tables; the message lists every problem found (or sums the plan up)."""
        found = self.problems()
        if found:
            items = "".join(f"<li>{_escape(p)}</li>" for p in found)
            self.message.setText(f"<span style='color:#e55'>{len(found)} problem(s):<ul>{items}</ul></span>")
            return False
        sp = self.species()
        keys = "keys 1-9" + (", then the keypoint list or the cycle key" if len(sp.keypoints) > 9 else "")
        self.message.setText(f"ok: {len(sp.bodies)} bodies, {len(sp.keypoints)} keypoints ({keys}), "
                             f"{len(sp.point_names)} points, {len(sp.skeleton)} skeleton edges, "
                             f"{len(sp.flip_pairs)} left/right pairs")
        return True

    def save(self, path: str | Path) -> Path | None:
        """Check and write the species to ``path`` (TOML, atomic); None (and the problems shown) when invalid."""
        if not self.check():
            return None
        self.saved_path = write_species(self.species(), path)
        self.message.setText(f"saved {self.saved_path}")
        return self.saved_path

    # ----------------------------------------------------------- helpers
    def _append(self, t: QtWidgets.QTableWidget, values) -> None:
        r = t.rowCount()
        t.insertRow(r)
        for c, v in enumerate(values):
            t.setItem(r, c, QtWidgets.QTableWidgetItem(str(v)))
        if t is self.keypoints:
            _show_colour(t.item(r, 2))

    def _add_row(self, t: QtWidgets.QTableWidget) -> None:
        """An empty row; a keypoint row starts with the last body and a fresh colour."""
        if t is not self.keypoints:
            t.insertRow(t.rowCount())
            return
        bodies = _rows(self.bodies)
        self._append(t, ["", bodies[-1][1] if bodies else "", self._suggest_colour()])

    def _suggest_colour(self) -> str:
        used = [QtGui.QColor(c).getRgb()[:3] for *_, c in _rows(self.keypoints)
                if QtGui.QColor.isValidColorName(c)]
        return "#%02x%02x%02x" % next_keypoint_colour(used)

    def _move(self, t: QtWidgets.QTableWidget, step: int) -> None:
        r = t.currentRow()
        s = r + step
        if r < 0 or not 0 <= s < t.rowCount():
            return
        for c in range(t.columnCount()):
            a, b = t.takeItem(r, c), t.takeItem(s, c)
            t.setItem(r, c, b)
            t.setItem(s, c, a)
        t.setCurrentCell(s, 0)

    def _pick_colour(self, r: int, c: int) -> None:
        if c != 2:
            return
        item = self.keypoints.item(r, 2) or QtWidgets.QTableWidgetItem("#ffffff")
        col = QtWidgets.QColorDialog.getColor(QtGui.QColor(item.text()), self)
        if col.isValid():
            item.setText(col.name())
            _show_colour(item)
            self.keypoints.setItem(r, 2, item)

    def _open(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Open species", "", "TOML (*.toml)")
        if path:
            try:
                other = SpeciesEditor(read_species(path), self.parent())
            except Pop3dError as exc:
                self.message.setText(str(exc))
                return
            other.show()

    def _save_as(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save species", f"{self.name_edit.text()}.toml",
                                                        "TOML (*.toml)")
        if path:
            try:
                self.save(path)
            except (Pop3dError, OSError, ValueError) as exc:  # e.g. a read-only folder
                self.message.setText(f"<span style='color:#e55'>{_escape(str(exc))}</span>")
