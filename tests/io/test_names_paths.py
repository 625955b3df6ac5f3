"""Names that become paths, and writers that stay inside their root (pop3d.names)."""

import os

import pytest

from pop3d.errors import FormatError, Pop3dError
from pop3d.names import MAX_NAME_LENGTH, check_name, inside_root, is_safe_name


@pytest.mark.parametrize("name", ["452_0107", "Cam1", "Pigeon03", "hd_beak", "bp1", "Sequence1_n03_01072022",
                                  "bird A", "x.y-z+1"])
def test_real_identifiers_are_valid(name):
    assert check_name(name, "bird") == name


@pytest.mark.parametrize("name", ["../../../../x/b", "..", ".", "a/b", "a\\b", "/etc/passwd", "C:x", "",
                                  " lead", "trail ", "tab\there", "nl\nx", "nul\x00x", "line\u2028sep",
                                  ".hidden", "-rf", "NUL", "con.txt", "x" * (MAX_NAME_LENGTH + 1), 17, None])
def test_unsafe_names_are_refused_in_one_line(name):
    assert not is_safe_name(name)
    with pytest.raises(FormatError) as info:
        check_name(name, "bird", where="Subjects.csv", line=3, column="Subject")
    msg = str(info.value)
    assert msg.startswith("Subjects.csv, line 3, column 'Subject': bird name") and "\n" not in msg.replace(
        repr(name), "")


def test_long_name_says_so_instead_of_errno_36():
    with pytest.raises(FormatError, match="longer than"):
        check_name("b" * 300, "bird")


def test_inside_root_accepts_sub_paths_and_refuses_escapes(tmp_path):
    assert inside_root(tmp_path, "Data", "x.csv") == tmp_path / "Data" / "x.csv"
    assert inside_root(tmp_path, "Data/sub/x.csv") == tmp_path / "Data/sub/x.csv"
    for parts in (("..", "x"), ("Data", "..", "..", "x"), ("/tmp/x",)):
        with pytest.raises(Pop3dError, match="outside"):
            inside_root(tmp_path, *parts)


def test_inside_root_refuses_a_symlink_out(tmp_path):
    root, outside = tmp_path / "ws", tmp_path / "elsewhere"
    root.mkdir()
    outside.mkdir()
    os.symlink(outside, root / "Data")
    with pytest.raises(Pop3dError, match="symbolic link"):
        inside_root(root, "Data", "x.csv")
