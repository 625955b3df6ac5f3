"""pop3d.io.extent.table_extent on a table larger than its two sampled ends: the same extent as a full scan, or None."""

import numpy as np
import pytest

from pop3d.io.csvtable import write_table
from pop3d.io.extent import EXTENT_SAMPLE_BYTES, _extent_of_text, table_extent


@pytest.fixture()
def table(tmp_path):
    rng = np.random.default_rng(5)
    n = 6000
    values = rng.uniform(0, 3840, size=(n, 6))
    values[rng.random(values.shape) < 0.2] = np.nan
    path = tmp_path / "T-Cam1-Keypoint2D.csv"
    write_table(path, np.arange(n), [f"b{i}_x" for i in range(6)], values)
    assert path.stat().st_size > 2 * EXTENT_SAMPLE_BYTES
    return path


def _lines(path):
    return path.read_bytes().split(b"\n")[:-1]


def _write(path, lines):
    path.write_bytes(b"\n".join(lines) + b"\n")


def test_the_ends_give_the_full_scan_s_extent(table):
    rows, last, cols = table_extent(table)
    assert (rows, last, cols) == _extent_of_text(table.read_bytes(), "frame")
    assert rows == len(_lines(table)) - 1 == last + 1 and cols == [f"b{i}_x" for i in range(6)]


def test_rows_missing_in_the_middle_count_as_the_frame_span(table):
    """Only the ends are read: the rows between are taken as there (the span read_sequence uses as F)."""
    lines = _lines(table)
    _write(table, lines[:2500] + lines[4500:])
    assert table_extent(table) == (6000, 5999, [f"b{i}_x" for i in range(6)])
    assert _extent_of_text(table.read_bytes(), "frame") is None  # a small file's full scan would see it


@pytest.mark.parametrize("damage", ["rows dropped at the start", "last row dropped but one", "absurd last frame",
                                    "quote at the end", "a short last row", "no newline at the end",
                                    "blank line at the start"])
def test_a_table_whose_ends_do_not_fit_is_left_to_the_full_read(table, damage):
    lines = _lines(table)
    if damage == "rows dropped at the start":
        lines = lines[:300] + lines[400:]
    elif damage == "last row dropped but one":
        lines = lines[:-2] + lines[-1:]
    elif damage == "absurd last frame":
        for k in range(1, 2001):  # the last 2000 rows renumbered to end at 99999999, consecutive
            fields = lines[-k].split(b",")
            lines[-k] = b",".join(fields[:1] + [str(100_000_000 - k).encode()] + fields[2:])
    elif damage == "quote at the end":
        lines[-5] = lines[-5] + b'"'
    elif damage == "a short last row":
        lines[-1] = b",".join(lines[-1].split(b",")[:3])
    elif damage == "blank line at the start":
        lines.insert(2, b"")
    _write(table, lines)
    if damage == "no newline at the end":
        table.write_bytes(table.read_bytes()[:-1])
    assert table_extent(table) is None
