"""read_table(rows=...): only the wanted rows parsed, the same values and errors as the whole read."""

import numpy as np
import pytest

from pop3d.errors import FormatError
from pop3d.io import csvtable
from pop3d.io.csvrows import pick_lines


def _table(tmp_path, n=40):
    rng = np.random.default_rng(8)
    v = rng.normal(0, 500, (n, 4))
    v[rng.random(v.shape) < 0.2] = np.nan
    return csvtable.write_table(tmp_path / "t.csv", np.arange(n) + 100, list("wxyz"), v, float_format="%r"), v


def test_rows_equal_the_whole_read_restricted(tmp_path, monkeypatch):
    monkeypatch.setattr(csvtable, "PARSE_ROWS", 3)
    p, v = _table(tmp_path)
    rows = np.array([0, 1, 5, 17, 38, 39, 40, 55])  # the last two are past the end
    tab = csvtable.read_table(p, rows=rows)
    assert np.array_equal(tab.frames, rows[:6] + 100) and tab.columns == list("wxyz")
    assert np.array_equal(tab.values, v[rows[:6]], equal_nan=True) and tab.warnings == []
    empty = csvtable.read_table(p, rows=np.zeros(0, int))
    assert empty.values.shape == (0, 4)


def test_pick_lines_refuses_text_it_cannot_count(tmp_path):
    assert pick_lines(b",frame,a\n0,0,1.5\n1,1,2.5\n", [1]) == b",frame,a\n1,1,2.5\n"
    for text in (b",frame,a\n0,0,1\n\n1,1,2\n", b',frame,a\n0,0,"1"\n', b",frame,a\r\n0,0,1\r\n", b",frame,a\n0,0,1"):
        assert pick_lines(text, [0]) is None
    with pytest.raises(ValueError):
        pick_lines(b",frame,a\n0,0,1\n1,1,2\n", [1, 0])


def test_a_blank_line_falls_back_to_the_whole_read(tmp_path):
    (tmp_path / "b.csv").write_text(",frame,a\n0,0,1.5\n\n1,1,2.5\n2,2,3.5\n")
    tab = csvtable.read_table(tmp_path / "b.csv", rows=[1, 2])
    assert tab.frames.tolist() == [1, 2] and tab.values[:, 0].tolist() == [2.5, 3.5]


def test_an_error_in_a_picked_row_names_its_line_in_the_file(tmp_path):
    rows = [f"{i},{i},{i}.5" for i in range(10)]
    rows[7] = "7,7,oops"
    (tmp_path / "e.csv").write_text(",frame,a\n" + "\n".join(rows) + "\n")
    with pytest.raises(FormatError) as whole:
        csvtable.read_table(tmp_path / "e.csv")
    with pytest.raises(FormatError) as picked:
        csvtable.read_table(tmp_path / "e.csv", rows=[2, 7])
    assert str(picked.value) == str(whole.value) and "line 9" in str(picked.value)
    assert csvtable.read_table(tmp_path / "e.csv", rows=[2, 8]).values[:, 0].tolist() == [2.5, 8.5]
