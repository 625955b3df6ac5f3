"""read_table's numeric columns: one copy per chunk when all are numeric, the bad cell named otherwise."""

import numpy as np
import pytest

from pop3d.errors import FormatError
from pop3d.io import csvtable


def test_numeric_chunks_read_exactly(tmp_path, monkeypatch):
    monkeypatch.setattr(csvtable, "PARSE_ROWS", 7)  # several chunks, the last one short
    rng = np.random.default_rng(4)
    v = rng.normal(0, 1000, (30, 5))
    v[rng.random(v.shape) < 0.2] = np.nan
    p = csvtable.write_table(tmp_path / "t.csv", np.arange(30), list("abcde"), v, float_format="%r")
    tab = csvtable.read_table(p)
    assert tab.columns == list("abcde") and np.array_equal(tab.frames, np.arange(30))
    assert np.array_equal(tab.values, v, equal_nan=True)


def test_a_text_cell_is_named_by_line_and_column(tmp_path, monkeypatch):
    monkeypatch.setattr(csvtable, "PARSE_ROWS", 4)
    rows = [f"{i},{i},{i * 1.5},{i * 2.5}" for i in range(10)]
    rows[6] = "6,6,9.0,abc"
    (tmp_path / "t.csv").write_text(",frame,x,y\n" + "\n".join(rows) + "\n")
    with pytest.raises(FormatError) as err:
        csvtable.read_table(tmp_path / "t.csv")
    assert "abc" in str(err.value) and "line 8" in str(err.value) and "y" in str(err.value)
