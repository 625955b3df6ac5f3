"""The packed-word CSV encoder (6 decimals, integer parts < 1e6) against the digit encoder and printf."""

import numpy as np
import pytest

from pop3d.io import _fastcsv

EDGES = [0.0, -0.0, np.nan, 0.5e-6, -0.5e-6, 1.5e-6, 2.5e-6, 0.4999999e-6, 999999.9999994, -999999.9999994,
         999999.9999995, 1e-7, -1e-7, 123.4565, 9.9999995, 1e5, -1e5, 99999.9999999, 3839.999999, 7.0, -7.0]


def _digit_encoder(values, ints):
    """The digit-by-digit path the packed one replaces (any decimals)."""
    parts = ([] if ints is None else [_fastcsv._prepare(np.asarray(ints, np.float64), 0)])
    parts.append(_fastcsv._prepare(np.asarray(values, np.float64), 6))
    return _fastcsv._encode_digits(parts, len(values))


def _printf(values, ints):
    rows = []
    for i, row in enumerate(values):
        cells = [] if ints is None else [str(int(x)) for x in ints[i]]
        cells += ["" if np.isnan(x) else ("%.6f" % x).replace("-0.000000", "0.000000") for x in row]
        rows.append(",".join(cells) + "\n")
    return "".join(rows).encode()


@pytest.mark.parametrize("ints", [None, "frames", "negative"])
def test_packed_equals_digit_encoder_and_printf(ints):
    rng = np.random.default_rng(11)
    blocks = [rng.uniform(0, 3840, (300, 40)), rng.normal(0, 2000, (300, 40)),
              rng.uniform(-1, 1, (300, 40)) * 10.0 ** rng.integers(-7, 6, (300, 40)),
              (rng.integers(-10**6, 10**6, (300, 40)) + 0.5) / 1e6, np.array([EDGES] * 3)]
    for v in blocks:
        v = v.copy()
        v[rng.random(v.shape) < 0.25] = np.nan
        col = {None: None, "frames": np.column_stack([np.arange(len(v)), np.arange(len(v)) + 35_000]),
               "negative": np.full((len(v), 1), -12)}[ints]
        got = _fastcsv.encode_rows(v, 6, col)
        assert got == _digit_encoder(v, col)
        exact = np.abs((np.abs(v) * 1e6) % 1 - 0.5) > 1e-3  # away from a rounding tie: printf agrees
        keep = np.where(np.isnan(v) | exact, v, np.nan)
        assert _fastcsv.encode_rows(keep, 6, col) == _printf(keep, col)


def test_large_integer_parts_use_the_digit_encoder():
    v = np.array([[1.5, 1234567.25, np.nan, -2.0], [1e6, -1e6, 0.0, 3.0]])
    assert _fastcsv.encode_rows(v, 6, np.array([[0, 7], [1, 8]])).decode() == (
        "0,7,1.500000,1234567.250000,,-2.000000\n1,8,1000000.000000,-1000000.000000,0.000000,3.000000\n")
    assert _fastcsv.encode_rows(np.array([[2.5]]), 6, np.array([[2_000_000]])) == b"2000000,2.500000\n"


def test_nan_last_column_and_all_nan_rows():
    v = np.array([[1.0, np.nan], [np.nan, np.nan]])
    assert _fastcsv.encode_rows(v, 6, np.array([[0, 5], [1, 6]])) == b"0,5,1.000000,\n1,6,,\n"
    assert _fastcsv.encode_rows(v, 6) == b"1.000000,\n,\n"
