"""The sequence tables read concurrently, a filtered twin not parsed twice, first-row reads checked."""

import numpy as np
import pytest

from pop3d.cli import main
from pop3d.errors import FormatError
from pop3d.io.csvtable import read_table
from pop3d.io.dataset import read_sequence
from pop3d.io.seqtables import same_bytes


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("seqtables")
    assert main(["synth", str(root), "--birds", "2", "--seconds", "3", "--no-video",
                 "--resolution", "960x540", "--no-progress"]) == 0
    return root


def _seq_dir(root):
    return next(root.glob("Pigeon*/Sequence*"))


def test_concurrent_read_equals_one_after_the_other(root):
    a, b = read_sequence(root, workers=1), read_sequence(root, workers=3)
    for name in ("points3d", "points2d", "bbox", "points2d_filtered"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.problems == b.problems


def _count_parses(monkeypatch):
    import pop3d.io.csvtable as ct

    seen = []
    real = ct.pd.read_csv
    monkeypatch.setattr(ct.pd, "read_csv", lambda *a, **k: seen.append(1) or real(*a, **k))
    return seen


def test_a_filtered_table_equal_to_its_2d_is_not_parsed_again(root, monkeypatch):
    seq = _seq_dir(root)
    k2 = next((seq / "Annotation").glob("*-Cam1-Keypoint2D.csv"))
    assert same_bytes(k2, k2.with_name(k2.name.replace("Keypoint2D", "Keypoint2DFiltered")))
    parses = _count_parses(monkeypatch)
    s = read_sequence(root)
    n_cams = len(s.cameras)
    assert len(parses) == 2 * n_cams + 1  # 2D and boxes per camera, one 3D; no filtered
    np.testing.assert_array_equal(s.points2d_filtered, s.points2d)
    assert s.points2d_filtered is not s.points2d  # an edit of the shown 2D does not reach the filtered


def test_a_filtered_table_that_differs_is_read(root, tmp_path, monkeypatch):
    import shutil

    copy = tmp_path / "root"
    shutil.copytree(root, copy)
    seq = _seq_dir(copy)
    filt = next((seq / "Annotation").glob("*-Cam2-Keypoint2DFiltered.csv"))
    lines = filt.read_text().splitlines(keepends=True)
    cells = lines[10].split(",")
    cells[2] = "12.5"
    lines[10] = ",".join(cells)
    filt.write_text("".join(lines))
    parses = _count_parses(monkeypatch)
    s = read_sequence(copy)
    assert len(parses) == 2 * len(s.cameras) + 2
    assert s.points2d_filtered[1].reshape(s.n_frames, -1)[9, 0] == 12.5
    assert s.points2d[1].reshape(s.n_frames, -1)[9, 0] != 12.5


def test_first_rows_read_is_checked_like_a_full_read(root, tmp_path):
    k3 = next((_seq_dir(root) / "Annotation").glob("*-Cam1-Keypoint3D.csv"))
    full, head = read_table(k3), read_table(k3, max_rows=10)
    assert head.frames.tolist() == list(range(10)) and head.columns == full.columns
    np.testing.assert_array_equal(head.values, full.values[:10])
    assert read_table(k3, max_rows=10**6).values.shape == full.values.shape
    bad = tmp_path / k3.name
    lines = k3.read_text().splitlines(keepends=True)
    lines[5] = lines[5].rstrip("\n") + ",1\n"
    bad.write_text("".join(lines))
    with pytest.raises(FormatError, match="line 6"):
        read_table(bad, max_rows=10)
    assert read_table(bad, max_rows=3).values.shape[0] == 3  # the bad line lies beyond the rows read


def test_a_table_parsed_in_chunks_reads_the_same_and_names_the_line(root, tmp_path, monkeypatch):
    import pop3d.io.csvtable as ct

    k3 = next((_seq_dir(root) / "Annotation").glob("*-Cam1-Keypoint3D.csv"))
    whole = read_table(k3)
    monkeypatch.setattr(ct, "PARSE_ROWS", 7)
    chunked = read_table(k3)
    np.testing.assert_array_equal(chunked.values, whole.values)
    np.testing.assert_array_equal(chunked.frames, whole.frames)
    assert chunked.columns == whole.columns
    lines = k3.read_text().splitlines(keepends=True)
    cells = lines[29].split(",")
    cells[4] = "abc"
    lines[29] = ",".join(cells)
    bad = tmp_path / k3.name
    bad.write_text("".join(lines))
    with pytest.raises(FormatError, match="line 30") as err:
        read_table(bad)
    assert "abc" in str(err.value)


def test_a_table_that_changes_while_it_is_parsed_is_refused(root, tmp_path, monkeypatch):
    import shutil

    import pop3d.io.csvtable as ct

    k3 = tmp_path / "t-Keypoint3D.csv"
    shutil.copy(next((_seq_dir(root) / "Annotation").glob("*-Cam1-Keypoint3D.csv")), k3)
    real, n_cols = ct.pd.read_csv, len(read_table(k3).columns)

    def read_csv(*a, **k):  # another program appends a row after the checks, before the parse
        with open(k3, "a") as fh:
            fh.write("999,999" + ",1" * n_cols + "\n")
        monkeypatch.setattr(ct.pd, "read_csv", real)
        return real(*a, **k)

    monkeypatch.setattr(ct.pd, "read_csv", read_csv)
    with pytest.raises(FormatError, match="changed while it was being read"):
        read_table(k3)
