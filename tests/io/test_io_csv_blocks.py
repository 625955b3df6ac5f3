"""The CSV body encoded in threaded blocks and streamed equals printf text, whatever the workers."""

from __future__ import annotations

import numpy as np

from pop3d.io.csvtable import encode_blocks, encode_table, read_table, write_table


def _values(n=5000, k=7, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, k)) * 10.0 ** rng.integers(-3, 4, size=(n, k))
    v[rng.random(v.shape) < 0.2] = np.nan
    v[0, 0], v[1, 1] = -0.0, -1e-9  # both print as 0.000000
    return v


def _printf(frames, values):
    def cell(x):
        if not np.isfinite(x):
            return ""
        text = "%.6f" % x
        return text[1:] if text == "-0.000000" else text
    return "".join(f"{i},{f}," + ",".join(cell(x) for x in row) + "\n"
                   for i, (f, row) in enumerate(zip(frames, values))).encode()


def test_threaded_blocks_equal_printf():
    v = _values()
    frames = np.arange(len(v)) + 3
    want = _printf(frames, v)
    for workers in (1, 2, 4):
        chunks = list(encode_blocks(frames, v, block=256, workers=workers))
        assert len(chunks) == -(-len(v) // 256)
        assert b"".join(chunks) == want
    assert encode_table(frames, v, block=300, workers=3) == want


def test_write_table_streams_the_same_file(tmp_path):
    v = _values(3000, 5, seed=1)
    frames = np.arange(len(v))
    cols = [f"c{j}" for j in range(v.shape[1])]
    p = write_table(tmp_path / "t.csv", frames, cols, v)
    assert p.read_bytes() == (",frame," + ",".join(cols) + "\n").encode() + _printf(frames, v)
    back = read_table(p)
    np.testing.assert_allclose(back.values, v, atol=5e-7, rtol=0)
