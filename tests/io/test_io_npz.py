"""pop3d.io.npz.load_npz: the same arrays as np.load, one read each, CRC checked, never unpickling."""

import zipfile

import numpy as np
import pytest

from pop3d.errors import FormatError
from pop3d.io.npz import load_npz


def _arrays():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(7, 3, 4, 2))
    a[2, 1] = np.nan
    return {"points": a, "frames": np.arange(7), "names": np.array(["hd_beak", "bp_tail"]),
            "empty": np.empty((0, 3)), "fortran": np.asfortranarray(rng.normal(size=(5, 4))),
            "scalar": np.array('{"a": 1}')}


@pytest.mark.parametrize("save", [np.savez, np.savez_compressed])
def test_the_arrays_np_load_gives(tmp_path, save):
    path = tmp_path / "a.npz"
    save(path, **_arrays())
    got = load_npz(path)
    with np.load(path, allow_pickle=False) as z:
        assert sorted(got) == sorted(z.files)
        for k in z.files:
            assert got[k].dtype == z[k].dtype and got[k].shape == z[k].shape
            np.testing.assert_array_equal(got[k], z[k])
    assert got["fortran"].flags.f_contiguous


def test_an_object_array_is_refused_not_unpickled(tmp_path):
    path = tmp_path / "o.npz"
    np.savez(path, ok=np.arange(3), bad=np.array([{"x": 1}], dtype=object))
    with pytest.raises(FormatError, match=r"bad\.npy.*object arrays are refused"):
        load_npz(path)


def test_a_damaged_member_is_named(tmp_path):
    path = tmp_path / "d.npz"
    np.savez(path, points=np.arange(1000.0))
    raw = bytearray(path.read_bytes())
    raw[raw.find(b"\x00\x00\x00\x00\x00\x00\x00\x40") + 8] ^= 0xFF  # one data byte inside the array
    path.write_bytes(bytes(raw))
    with pytest.raises(FormatError, match=r"points\.npy: CRC-32 mismatch"):
        load_npz(path)


def test_not_a_zip_and_a_truncated_file_are_format_errors(tmp_path):
    path = tmp_path / "x.npz"
    path.write_bytes(b"not a zip at all")
    with pytest.raises(FormatError, match="unreadable npz archive"):
        load_npz(path)
    np.savez(path, points=np.arange(1000.0))
    with zipfile.ZipFile(path) as zf:
        offset = zf.infolist()[0].header_offset
    path.write_bytes(path.read_bytes()[:offset + 400])
    with pytest.raises(FormatError):
        load_npz(path)
