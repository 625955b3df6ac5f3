"""Hostile calibration pickles: no side effect, no memory corruption, one clear refusal.

Each hostile file is loaded in a child process, so a segfault (what numpy does
with an object array whose pointers come from the file) fails the test instead
of killing pytest.
"""

import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pop3d.errors import FormatError, UnsafePickleError
from pop3d.io.calibration import read_extrinsics, read_intrinsics
from pop3d.pickles import dumps_pickle, loads_pickle

try:
    from numpy._core.multiarray import _reconstruct
except ImportError:  # numpy 1
    from numpy.core.multiarray import _reconstruct

ROOT = Path(__file__).resolve().parents[2]


class _Reduce:
    """Pickles as ``func(*args)`` (with an optional BUILD state), without running it."""

    def __init__(self, func, args, state=None):
        self.func, self.args, self.state = func, args, state

    def __reduce__(self):
        return (self.func, self.args) if self.state is None else (self.func, self.args, self.state)


def _load_in_child(path: Path) -> subprocess.CompletedProcess:
    code = ("import sys\nfrom pop3d.pickles import load_pickle\nfrom pop3d.errors import Pop3dError\n"
            "try:\n    obj = load_pickle(sys.argv[1])\n    print('LOADED', type(obj).__name__)\n"
            "except Pop3dError as exc:\n    print('REFUSED', exc)\n    sys.exit(2)\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                          env=env, timeout=60)


RAW = b"\x41" * 72  # would be 9 object pointers 0x4141414141414141

HOSTILE = {
    "object_array_by_ndarray_call": _Reduce(np.ndarray, ((9,), np.dtype("O"), RAW)),
    "float_array_by_ndarray_call": _Reduce(np.ndarray, ((9,), np.dtype("f8"), RAW)),
    "object_array_by_reconstruct_state": _Reduce(_reconstruct, (np.ndarray, (0,), b"b"),
                                                 (1, (9,), np.dtype("O"), False, RAW)),
    "object_array_with_list_state": _Reduce(_reconstruct, (np.ndarray, (0,), b"b"),
                                            (1, (2,), np.dtype("O"), False, [1, 2])),
    "short_buffer_for_shape": _Reduce(_reconstruct, (np.ndarray, (0,), b"b"),
                                      (1, (1000,), np.dtype("f8"), False, b"\0" * 8)),
    "dtype_with_object_flags": _Reduce(np.dtype, ("f8", False, True),
                                       (3, "<", None, None, None, -1, -1, 0x3F)),
    "dtype_with_fake_itemsize": _Reduce(np.dtype, ("f8", False, True),
                                        (3, "<", None, None, None, 4096, 8, 0)),
    "structured_dtype_with_object_field": _Reduce(np.dtype, ("V16", False, True),
                                                  (3, "|", None, ("a",), {"a": (np.dtype("O"), 0)},
                                                   16, 1, 0x3F)),
    "object_scalar": _Reduce(np.dtype, ("O8", False, True)),
    "shell_command": _Reduce(os.system, ("touch {marker}",)),
    "eval_builtin": _Reduce(eval, ("__import__('os').system('touch {marker}')",)),
}


@pytest.mark.parametrize("name,protocol", [(n, 4) for n in sorted(HOSTILE)]
                         + [("object_array_by_reconstruct_state", 2), ("shell_command", 2)])
def test_hostile_pickle_is_refused_without_side_effect(tmp_path, name, protocol):
    marker = tmp_path / "marker"
    obj = HOSTILE[name]
    if obj.func in (os.system, eval):
        obj = _Reduce(obj.func, (obj.args[0].format(marker=marker),))
    path = tmp_path / f"{name}.p"
    path.write_bytes(pickle.dumps((np.eye(3), obj), protocol=protocol))
    r = _load_in_child(path)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)  # negative = killed by a signal
    out = r.stdout.strip()
    assert out.startswith("REFUSED") and "\n" not in out and str(path) in out
    assert not marker.exists()


def test_refusal_is_an_unsafe_pickle_error_naming_the_file():
    data = pickle.dumps(HOSTILE["float_array_by_ndarray_call"])
    with pytest.raises(UnsafePickleError, match=r"cam\.p: refused to call ndarray"):
        loads_pickle(data, "cam.p")


def test_plain_mode_refuses_numpy():
    with pytest.raises(UnsafePickleError):
        loads_pickle(pickle.dumps(np.arange(3)), "attr", plain=True)
    assert loads_pickle(pickle.dumps([(1, ["a", "b"]), 2.5]), "attr", plain=True) == [(1, ["a", "b"]), 2.5]


def test_numpy_builtin_dtype_is_never_modified():
    state = (3, ">", None, None, None, -1, -1, 0)
    loads_pickle(pickle.dumps(_Reduce(np.dtype, ("f8", False, True), state)))
    assert np.dtype("f8").byteorder == "=" and np.dtype("f8").str == "<f8"


@pytest.mark.parametrize("protocol", [2, 3])
def test_numpy1_calibration_pickles_load(tmp_path, protocol):
    """Pickles as the dataset's numpy-1 environment wrote them (``numpy.core`` names)."""
    K = np.array([[1800.0, 0, 1919.5], [0, 1800.0, 1079.5], [0, 0, 1]])
    dist = np.array([[0.1, -0.05, 0.001, 0.002, 0.01]])
    raw = pickle.dumps((K, dist), protocol=protocol).replace(b"numpy._core", b"numpy.core")
    assert b"numpy.core.multiarray" in raw
    (tmp_path / "T-Cam1-Intrinsics.p").write_bytes(raw)
    K2, d2 = read_intrinsics(tmp_path / "T-Cam1-Intrinsics.p")
    assert np.array_equal(K2, K) and np.array_equal(d2, dist.ravel())


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_numpy2_calibration_pickles_load(tmp_path, protocol):
    rvec, tvec = np.array([[0.1], [0.2], [0.3]]), np.asfortranarray(np.array([[10.0], [20.0], [3000.0]]))
    (tmp_path / "e.p").write_bytes(pickle.dumps((rvec, tvec), protocol=protocol))
    r, t = read_extrinsics(tmp_path / "e.p")
    assert np.array_equal(r, rvec.ravel()) and np.array_equal(t, tvec.ravel())


def test_scalars_bools_and_ints_round_trip():
    obj = [np.float32(1.5), np.int16(-3), np.bool_(True), np.arange(6, dtype=np.uint8).reshape(2, 3),
           np.array([1 + 2j]), np.zeros((0, 3))]
    back = loads_pickle(dumps_pickle(obj))
    assert [type(x) for x in back] == [type(x) for x in obj]
    assert all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(back, obj))


@pytest.mark.parametrize("data", [b"", b"\x80\x04", b"garbage", b"\x80\x02]q\x00(K\x01"])
def test_corrupt_bytes_are_format_errors(data):
    with pytest.raises(FormatError, match="not a readable pickle"):
        loads_pickle(data, "x.p")
