"""pop3d.io.npz.map_npz: the large members memory-mapped (copy-on-write), their CRC checked on demand."""

import numpy as np
import pytest

from pop3d.errors import FormatError
from pop3d.io.npz import load_npz, map_npz


def _save(path):
    rng = np.random.default_rng(3)
    np.savez(path, big=rng.normal(size=(300, 40, 3)), fortran=np.asfortranarray(rng.normal(size=(200, 60))),
             small=np.arange(5), names=np.array(["a", "bb"]))


def test_the_same_arrays_as_an_eager_read_large_ones_mapped(tmp_path):
    path = tmp_path / "a.npz"
    _save(path)
    mapped, eager = map_npz(path), load_npz(path)
    assert sorted(mapped.arrays) == sorted(eager) and mapped.unchecked == ["big", "fortran"]
    for k, a in eager.items():
        assert mapped.arrays[k].dtype == a.dtype and mapped.arrays[k].shape == a.shape
        np.testing.assert_array_equal(mapped.arrays[k], a)
    assert isinstance(mapped.arrays["big"], np.memmap) and not isinstance(mapped.arrays["small"], np.memmap)
    assert mapped.arrays["fortran"].flags.f_contiguous
    mapped.arrays["big"][0, 0, 0] = 1e9  # copy-on-write: this process's copy only
    np.testing.assert_array_equal(load_npz(path)["big"], eager["big"])
    assert mapped.verify() and mapped.unchecked == []  # the file's bytes are checked, not the edited copy


def test_the_check_reads_the_file_that_was_mapped_even_once_replaced(tmp_path):
    import os

    path, other = tmp_path / "a.npz", tmp_path / "b.npz"
    _save(path)
    mapped = map_npz(path)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 4] ^= 0xFF
    other.write_bytes(bytes(raw))
    os.replace(other, path)  # as pop3d's writers replace files: the mapping keeps the old inode
    assert mapped.verify()
    with pytest.raises(FormatError, match="CRC-32 mismatch"):
        map_npz(path).verify()


def test_a_damaged_mapped_member_fails_its_check_naming_file_and_member(tmp_path):
    path = tmp_path / "d.npz"
    _save(path)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 4] ^= 0xFF  # inside "big" (the first member, most of the file)
    path.write_bytes(bytes(raw))
    mapped = map_npz(path)  # opens: the zip directory and the headers are intact
    with pytest.raises(FormatError, match=r"d\.npz.*big\.npy: CRC-32 mismatch"):
        mapped.verify()
    with pytest.raises(FormatError, match=r"big\.npy: CRC-32 mismatch"):
        load_npz(path)


def test_a_cancelled_check_leaves_the_rest_unchecked(tmp_path):
    path = tmp_path / "c.npz"
    _save(path)
    mapped = map_npz(path)
    assert not mapped.verify(cancelled=lambda: True) and mapped.unchecked == ["big", "fortran"]


def test_a_member_reaching_past_the_end_is_refused_before_mapping(tmp_path):
    import zipfile

    path = tmp_path / "t.npz"
    _save(path)
    with zipfile.ZipFile(path) as zf:
        big = zf.getinfo("big.npy")
    raw = path.read_bytes()
    directory = raw.index(b"PK\x01\x02")  # keep the zip directory, lose the end of "big"'s data
    cut = raw[:big.header_offset + 30 + len("big.npy") + 128 + 1000] + raw[directory:]
    path.write_bytes(cut)
    with pytest.raises(FormatError, match=r"t\.npz"):
        map_npz(path)
