"""read_table of a large plain table: parsed in parts on threads, the values and errors of one parse."""

import numpy as np
import pytest

from pop3d.errors import FormatError
from pop3d.io import csvsplit, csvtable


def _table(tmp_path, n=301):
    rng = np.random.default_rng(21)
    v = rng.normal(0, 500, (n, 5))
    v[rng.random(v.shape) < 0.2] = np.nan
    return csvtable.write_table(tmp_path / "t.csv", np.arange(n) + 7, list("vwxyz"), v, float_format="%r"), v


def _one_parse(p):
    import pop3d.io.csvsplit as module

    keep = module.SPLIT_BYTES
    module.SPLIT_BYTES = 1 << 62
    try:
        return csvtable.read_table(p)
    finally:
        module.SPLIT_BYTES = keep


@pytest.mark.parametrize("parts", [2, 3, 7])
def test_parts_give_the_values_of_one_parse(tmp_path, monkeypatch, parts):
    p, v = _table(tmp_path)
    monkeypatch.setattr(csvtable, "PARSE_ROWS", 16)  # several chunks per part
    monkeypatch.setattr(csvsplit, "SPLIT_BYTES", 1024)
    monkeypatch.setattr(csvsplit, "PARTS", parts)
    raw = p.read_bytes()
    frames, columns, values = csvsplit.parse_in_parts(p, raw, True, "frame")  # it did split
    tab = csvtable.read_table(p)
    ref = _one_parse(p)
    assert np.array_equal(frames, np.arange(301) + 7) and columns == list("vwxyz")
    assert np.array_equal(values, v, equal_nan=True)
    assert np.array_equal(tab.frames, ref.frames) and tab.columns == ref.columns and tab.warnings == ref.warnings
    assert np.array_equal(tab.values, ref.values, equal_nan=True)


def test_the_first_error_in_the_file_is_reported(tmp_path, monkeypatch):
    monkeypatch.setattr(csvtable, "PARSE_ROWS", 16)
    monkeypatch.setattr(csvsplit, "SPLIT_BYTES", 1024)
    rows = [f"{i},{i},{i}.5,{-i}.25" for i in range(400)]
    rows[350] = "350,350,late,1"
    (tmp_path / "late.csv").write_text(",frame,a,b\n" + "\n".join(rows) + "\n")
    with pytest.raises(FormatError) as late:  # only the second part is wrong: its line in the file
        csvtable.read_table(tmp_path / "late.csv")
    assert "line 352" in str(late.value) and "'late'" in str(late.value)
    rows[20] = "20,20,early,1"
    (tmp_path / "both.csv").write_text(",frame,a,b\n" + "\n".join(rows) + "\n")
    with pytest.raises(FormatError) as both:
        csvtable.read_table(tmp_path / "both.csv")
    assert "line 22" in str(both.value) and "'early'" in str(both.value)
    assert str(both.value) == str(pytest.raises(FormatError, _one_parse, tmp_path / "both.csv").value)
    with pytest.raises(FormatError, match="line 22"):  # from the parts themselves
        csvsplit.parse_in_parts(tmp_path / "both.csv", (tmp_path / "both.csv").read_bytes(), True, "frame")


def test_text_it_cannot_count_is_parsed_in_one_go(tmp_path, monkeypatch):
    monkeypatch.setattr(csvsplit, "SPLIT_BYTES", 16)
    body = "".join(f"{i},{i},{i}.5\n" for i in range(50))
    for text in (",frame,a\n" + body + "\n" + body, ',frame,a\n0,0,"1"\n' + body,
                 (",frame,a\n" + body).replace("\n", "\r\n"), ",frame,a\n" + body.rstrip("\n")):
        assert csvsplit.parse_in_parts(tmp_path, text.encode(), True, "frame") is None
    lines = body.splitlines(True)
    (tmp_path / "blank.csv").write_text(",frame,a\n" + "".join(lines[:20]) + "\n" + "".join(lines[20:]))
    tab = csvtable.read_table(tmp_path / "blank.csv")
    assert len(tab.frames) == 50 and tab.values[-1, 0] == 49.5


def test_a_missing_frame_column_is_named(tmp_path, monkeypatch):
    monkeypatch.setattr(csvsplit, "SPLIT_BYTES", 16)
    (tmp_path / "nf.csv").write_text(",a,b\n" + "".join(f"{i},{i}.5,1\n" for i in range(40)))
    with pytest.raises(FormatError, match="no 'frame' column"):
        csvtable.read_table(tmp_path / "nf.csv")


def test_long_lines_and_a_header_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(csvsplit, "SPLIT_BYTES", 64)
    monkeypatch.setattr(csvsplit, "PARTS", 7)
    cols = [f"c{j}" for j in range(40)]
    head = ",frame," + ",".join(cols) + "\n"
    rows = [f"{i},{i}," + ",".join(f"{i * j}.25" for j in range(40)) + "\n" for i in range(2)]  # 2 rows, 7 parts
    (tmp_path / "long.csv").write_text(head + "".join(rows))
    tab = csvtable.read_table(tmp_path / "long.csv")
    assert tab.frames.tolist() == [0, 1] and tab.values[1, 3] == 3.25 and tab.columns == cols
    (tmp_path / "head.csv").write_text(head)
    alone = csvtable.read_table(tmp_path / "head.csv")
    assert alone.values.shape == (0, 40) and alone.columns == cols
