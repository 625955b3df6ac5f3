"""FlagTable: a read-only table whose cells are computed when shown (for tens of thousands of QA flags).

A ``QTableWidget`` builds one item per cell: listing the 18,000 flags of a 36,000-frame,
10-bird sequence took seconds (and minutes with content-fitted columns). This view asks a
callback for the text of the rows on screen only, so listing any number of rows is a model
reset. It keeps the small part of the ``QTableWidget`` API the review panel, its tests and
the flag strip use: ``rowCount()``, ``currentRow()``, ``setCurrentCell()``,
``item(r, c).text()`` and the ``currentCellChanged`` signal.
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6 import QtCore, QtWidgets

__all__ = ["FlagTable"]

CellText = Callable[[int, int], str]


class _Model(QtCore.QAbstractTableModel):
    def __init__(self, columns, parent=None) -> None:
        super().__init__(parent)
        self.columns = list(columns)
        self.n_rows = 0
        self.cell: CellText = lambda r, c: ""

    def rowCount(self, parent=QtCore.QModelIndex()) -> int:  # noqa: B008 (Qt API)
        return 0 if parent.isValid() else self.n_rows

    def columnCount(self, parent=QtCore.QModelIndex()) -> int:  # noqa: B008 (Qt API)
        return 0 if parent.isValid() else len(self.columns)

    def data(self, index, role=QtCore.Qt.ItemDataRole.DisplayRole):
        if role == QtCore.Qt.ItemDataRole.DisplayRole and index.isValid():
            return self.cell(index.row(), index.column())
        return None

    def headerData(self, section, orientation, role=QtCore.Qt.ItemDataRole.DisplayRole):
        if role == QtCore.Qt.ItemDataRole.DisplayRole and orientation == QtCore.Qt.Orientation.Horizontal:
            return self.columns[section]
        return None


class _Cell:
    """What ``item(r, c)`` returns: the cell's text now."""

    def __init__(self, table: FlagTable, row: int, column: int) -> None:
        self._table, self.row, self.column = table, row, column

    def text(self) -> str:
        return str(self._table.model().cell(self.row, self.column))


class FlagTable(QtWidgets.QTableView):
    """Rows of text from a callback; single row selection, not editable.

    Parameters
    ----------
    columns : list of str
        Column titles.
    parent : QWidget, optional

    Signals
    -------
    currentCellChanged(int row, int column, int previous_row, int previous_column)
        As ``QTableWidget``'s; row -1 when nothing is current.
    """

    currentCellChanged = QtCore.Signal(int, int, int, int)

    def __init__(self, columns, parent=None) -> None:
        super().__init__(parent)
        self.setModel(_Model(columns, self))
        self.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.SingleSelection)
        self.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.verticalHeader().setVisible(False)
        self.horizontalHeader().setStretchLastSection(True)
        self.selectionModel().currentChanged.connect(
            lambda cur, prev: self.currentCellChanged.emit(cur.row(), cur.column(), prev.row(), prev.column()))

    def set_rows(self, n_rows: int, cell: CellText) -> None:
        """Show ``n_rows`` rows whose text is ``cell(row, column)`` (asked only for rows on screen)."""
        m = self.model()
        m.beginResetModel()
        m.n_rows, m.cell = int(n_rows), cell
        m.endResetModel()
        self.resizeColumnsToContents()  # Qt measures at most 1000 rows

    def refresh_column(self, column: int) -> None:
        """The texts of ``column`` changed: redraw it."""
        m = self.model()
        if m.n_rows:
            m.dataChanged.emit(m.index(0, column), m.index(m.n_rows - 1, column))

    def rowCount(self) -> int:
        """Rows listed."""
        return self.model().n_rows

    def currentRow(self) -> int:
        """The current row, or -1."""
        idx = self.currentIndex()
        return idx.row() if idx.isValid() else -1

    def setCurrentCell(self, row: int, column: int) -> None:
        """Make (row, column) current and select its row."""
        self.setCurrentIndex(self.model().index(int(row), int(column)))

    def item(self, row: int, column: int) -> _Cell | None:
        """The cell at (row, column), or None outside the table."""
        m = self.model()
        if 0 <= row < m.n_rows and 0 <= column < len(m.columns):
            return _Cell(self, row, column)
        return None
