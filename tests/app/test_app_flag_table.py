"""The review list at the paper's scale: FlagTable computes cells when shown, so 18,000+ flags list at once."""

import numpy as np
import pytest

from app.flag_table import FlagTable
from app.review_panel import VERDICT_COLUMN

pytestmark = pytest.mark.gui


def test_cells_come_from_the_callback_and_refresh(qtbot):
    data = {"suffix": "a"}
    asked = set()

    def cell(r, c):
        asked.add(r)
        return f"{r}:{c}{data['suffix']}"

    t = FlagTable(["x", "y"])
    qtbot.addWidget(t)
    t.resize(300, 200)
    t.show()
    t.set_rows(50_000, cell)
    qtbot.waitExposed(t)
    assert t.rowCount() == 50_000 and t.currentRow() == -1
    assert t.item(49_999, 1).text() == "49999:1a" and t.item(50_000, 0) is None
    assert len(asked - {49_999}) < 1_500  # only rows on screen (and Qt's width sample) were asked
    with qtbot.waitSignal(t.currentCellChanged) as sig:
        t.setCurrentCell(123, 0)
    assert sig.args[0] == 123 and t.currentRow() == 123
    assert t.selectionModel().isRowSelected(123)
    data["suffix"] = "b"
    t.refresh_column(1)
    assert t.item(123, 1).text() == "123:1b"


def test_review_panel_lists_twenty_thousand_flags(qtbot, tools):
    from pop3d.state.session import Flags

    s, rp = tools.session, tools.review_panel
    old = s.flags
    rng = np.random.default_rng(1)
    n = 20_000
    frames = rng.integers(0, s.n_frames, n)
    try:
        s.set_flags(Flags(frames, rng.integers(0, len(s.birds), n), np.full(n, -1), np.array(["gesd"] * n, object),
                          rng.random(n)))
        rp.reload()
        assert rp.table.rowCount() == n
        r = n // 2
        frame, bird, part = rp.key(r)
        assert rp.table.item(r, 0).text() == str(frame) and rp.table.item(r, 1).text() == bird
        assert part == "" and rp.table.item(r, 2).text() == "all"
        assert [rp.key(i)[0] for i in range(0, n, 997)] == sorted(rp.key(i)[0] for i in range(0, n, 997))
        assert rp.table.item(r, VERDICT_COLUMN).text() in ("", "accept", "reject", "fix")
    finally:
        s.set_flags(old)
        rp.reload()
