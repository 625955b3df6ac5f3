"""SpeciesEditor: a new body plan (rigid bodies, markers, keypoints, skeleton, colours, left/right pairs).

Annotating a new species starts here. The editor is a dialog of four tables:

* bodies: name, prefix, markers (comma separated, at least 3);
* keypoints: name (with the body prefix, e.g. ``hd_beak``), body prefix, colour
  (``#rrggbb``; double click picks one); table order = annotation order (keys 1-9);
* skeleton edges and left/right pairs: two point names per row.

:meth:`SpeciesEditor.species` builds a :class:`pop3d.species.Species` and checks it
the way :func:`pop3d.species.read_species` does (a bad entry raises
:class:`pop3d.errors.SpeciesError` naming the field); *Save* writes it with
:func:`pop3d.species.write_species` (atomic TOML).
"""

from __future__ import annotations

from pathlib import Path

from PySide6 import QtGui, QtWidgets

from pop3d.errors import Pop3dError
from pop3d.species import Keypoint, RigidBody, Species, read_species, write_species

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


class SpeciesEditor(QtWidgets.QDialog):
    """Edit a species and save it as TOML.

    Parameters
    ----------
    species : pop3d.species.Species, the starting point (e.g. the pigeon)
    parent : QWidget, optional
    """

    def __init__(self, species: Species, parent=None) -> None:
        super().__init__(parent)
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
        self.skeleton = _table(["from", "to"], [list(e) for e in species.skeleton], self)
        self.pairs = _table(["left", "right"], [list(e) for e in species.flip_pairs], self)
        tabs = QtWidgets.QTabWidget(self)
        for title, t in (("Rigid bodies", self.bodies), ("Keypoints", self.keypoints),
                         ("Skeleton", self.skeleton), ("Left/right pairs", self.pairs)):
            page = QtWidgets.QWidget(tabs)
            pl = QtWidgets.QVBoxLayout(page)
            pl.addWidget(t)
            row = QtWidgets.QHBoxLayout()
            for text, fn in (("Add row", lambda _=False, t=t: t.insertRow(t.rowCount())),
                             ("Remove row", lambda _=False, t=t: t.removeRow(max(t.currentRow(), 0))),
                             ("Up", lambda _=False, t=t: self._move(t, -1)),
                             ("Down", lambda _=False, t=t: self._move(t, 1))):
                b = QtWidgets.QPushButton(text, page)
                b.clicked.connect(fn)
                row.addWidget(b)
            pl.addLayout(row)
            tabs.addTab(page, title)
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

    # ----------------------------------------------------------- model
    def species(self) -> Species:
        """The species in the tables, checked (SpeciesError / Pop3dError naming the problem)."""
        import tempfile

        bodies = tuple(RigidBody(n, p, tuple(m.strip() for m in ms.split(",") if m.strip()))
                       for n, p, ms in _rows(self.bodies))
        kps = tuple(Keypoint(n, b, c or "#ffffff") for n, b, c in _rows(self.keypoints))
        sk = tuple(tuple(r) for r in _rows(self.skeleton))
        fp = tuple(tuple(r) for r in _rows(self.pairs))
        sp = Species(self.name_edit.text().strip(), bodies, kps, sk, fp)
        with tempfile.TemporaryDirectory() as tmp:  # the reader's checks, exactly
            return read_species(write_species(sp, Path(tmp) / "species.toml"))

    def check(self) -> bool:
        """Check the tables; the message says what is wrong."""
        try:
            sp = self.species()
        except (Pop3dError, ValueError) as exc:
            self.message.setText(f"<span style='color:#e55'>{exc}</span>")
            return False
        self.message.setText(f"ok: {len(sp.bodies)} bodies, {len(sp.keypoints)} keypoints, "
                             f"{len(sp.point_names)} points")
        return True

    def save(self, path) -> Path:
        """Check and write the species to ``path`` (TOML, atomic)."""
        self.saved_path = write_species(self.species(), path)
        self.message.setText(f"saved {self.saved_path}")
        return self.saved_path

    # ----------------------------------------------------------- helpers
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
            except (Pop3dError, ValueError) as exc:
                self.message.setText(f"<span style='color:#e55'>{exc}</span>")
