"""The restricted unpickler and numpy-1-compatible pickles."""

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from pop3d.errors import UnsafePickleError
from pop3d.pickles import dump_pickle, dumps_pickle, load_pickle, loads_pickle


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned > /tmp/pop3d_pwned",))


def test_refuses_code_execution(tmp_path):
    marker = "/tmp/pop3d_pwned"
    if os.path.exists(marker):
        os.unlink(marker)
    p = tmp_path / "evil.p"
    p.write_bytes(pickle.dumps(_Evil()))
    with pytest.raises(UnsafePickleError, match="refused"):
        load_pickle(p)
    assert not os.path.exists(marker)


def test_refuses_arbitrary_class_even_inside_numpy_namespace():
    data = pickle.dumps(np.random.default_rng(0))
    with pytest.raises(UnsafePickleError):
        loads_pickle(data)


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_reads_numpy_pickles_of_any_protocol(protocol):
    obj = (np.eye(3), np.zeros((1, 5)), [np.int64(3)], {"a": np.arange(4)})
    out = loads_pickle(pickle.dumps(obj, protocol=protocol))
    assert np.array_equal(out[0], obj[0]) and out[0].dtype == np.float64
    assert out[1].shape == (1, 5) and out[2][0] == 3 and np.array_equal(out[3]["a"], np.arange(4))


def test_written_pickles_name_numpy_core_not_numpy__core(tmp_path):
    obj = (np.eye(3), np.ones((1, 5)))
    raw = dumps_pickle(obj)
    assert b"numpy._core" not in raw and b"numpy.core.multiarray" in raw
    p = dump_pickle(obj, tmp_path / "K.p")
    back = load_pickle(p)
    assert np.array_equal(back[0], obj[0]) and back[1].shape == (1, 5)
    # plain pickle (as numpy-1 era readers do) loads it too
    code = f"import pickle;o=pickle.load(open({str(p)!r},'rb'));print(o[1].shape)"
    r = subprocess.run([sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "(1, 5)", r.stderr


def test_truncated_pickle_is_a_format_error(tmp_path):
    p = tmp_path / "bad.p"
    p.write_bytes(dumps_pickle(np.eye(3))[:20])
    with pytest.raises(Exception, match="bad.p"):
        load_pickle(p)
