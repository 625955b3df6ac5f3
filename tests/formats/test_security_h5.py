"""Hostile prediction H5 files: a pickled cell or attribute runs nothing; a crash is one clear line."""

from __future__ import annotations

import faulthandler
import os
import pickle
import warnings

import h5py
import numpy as np
import pandas as pd
import pytest

from pop3d.errors import FormatError, Pop3dError, UnsafePickleError
from pop3d.guard import guarded
from pop3d.qa.predictions import load_predictions, read_prediction_file

warnings.filterwarnings("ignore", category=pd.errors.PerformanceWarning)


class _Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _dlc_frame(n=4):
    cols = pd.MultiIndex.from_product([["DLC"], ["b1"], ["beak", "nose"], ["x", "y", "likelihood"]],
                                      names=["scorer", "individuals", "bodyparts", "coords"])
    return pd.DataFrame(np.arange(n * 6, dtype=float).reshape(n, 6), columns=cols)


def test_pickled_cell_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    df = _dlc_frame()
    df[("DLC", "b1", "evil", "x")] = [_Payload(marker)] * len(df)   # an object column: pickled
    path = tmp_path / "T-Cam1-DLC.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        df.to_hdf(path, key="df_with_missing", mode="w")
    with pytest.raises(FormatError, match="T-Cam1-DLC.h5"):
        read_prediction_file(path)
    assert not marker.exists()


def test_pickled_row_labels_run_nothing(tmp_path):
    marker = tmp_path / "ran"
    df = _dlc_frame(2)
    df.index = pd.Index([_Payload(marker), 3], dtype=object)
    path = tmp_path / "p-Cam1.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        df.to_hdf(path, key="df_with_missing", mode="w")
    with pytest.raises(FormatError):
        read_prediction_file(path)
    assert not marker.exists()


@pytest.mark.parametrize("attr", ["non_index_axes", "info", "values_block_0_kind", "index_cols"])
def test_pickled_attribute_payload_runs_nothing(tmp_path, attr):
    marker = tmp_path / "ran"
    path = tmp_path / "p-Cam1.h5"
    _dlc_frame().to_hdf(path, key="df_with_missing", mode="w", format="table")
    with h5py.File(path, "a") as f:
        node = f["df_with_missing/table"] if attr.startswith("values_block") else f["df_with_missing"]
        node.attrs[attr] = np.bytes_(pickle.dumps(_Payload(marker), protocol=0))
    try:
        raw = read_prediction_file(path)     # an attribute not needed may be ignored: valid data
        assert raw.bodyparts == ["beak", "nose"]
    except UnsafePickleError as exc:
        assert "refused" in str(exc) and "\n" not in str(exc)
    assert not marker.exists()


def test_table_attributes_decode_to_the_right_columns(tmp_path):
    path = tmp_path / "p-Cam1.h5"
    df = _dlc_frame()
    df.to_hdf(path, key="df_with_missing", mode="w", format="table")
    raw = read_prediction_file(path)
    assert raw.individuals == ["b1"] and raw.bodyparts == ["beak", "nose"]
    np.testing.assert_array_equal(raw.xy[:, 0, :, 0], df.xs("x", level="coords", axis=1).to_numpy())
    np.testing.assert_array_equal(raw.likelihood[:, 0], df.xs("likelihood", level="coords", axis=1).to_numpy())


@pytest.mark.parametrize("content", [b"", b"not hdf5 at all" * 10, b"\x89HDF\r\n\x1a\n" + b"\0" * 40])
def test_not_or_broken_hdf5_is_one_line(tmp_path, content):
    path = tmp_path / "x-Cam1.h5"
    path.write_bytes(content)
    with pytest.raises(FormatError, match="x-Cam1.h5") as info:
        read_prediction_file(path)
    assert "\n" not in str(info.value)


def test_truncated_prediction_h5(tmp_path):
    path = tmp_path / "p-Cam1.h5"
    _dlc_frame(50).to_hdf(path, key="df_with_missing", mode="w", format="table")
    data = path.read_bytes()
    for cut in (len(data) // 3, len(data) // 2, len(data) - 100):
        path.write_bytes(data[:cut])
        with pytest.raises(FormatError, match="p-Cam1.h5"):
            read_prediction_file(path)


def _segfault(path):
    faulthandler.disable()
    faulthandler._sigsegv()


def test_crash_in_the_parser_is_a_format_error(tmp_path):
    """A segfault in the child (here faulthandler's own test crash) becomes one FormatError."""
    path = tmp_path / "bad.h5"
    path.write_bytes(b"x")
    with pytest.raises(FormatError, match=r"bad.h5: the HDF5 file parser crashed \(SIGSEGV\)"):
        guarded(_segfault, path, what="HDF5 file")


def test_names_that_match_nothing_are_an_error(tmp_path):
    path = tmp_path / "p-Cam1.h5"
    _dlc_frame().to_hdf(path, key="df_with_missing", mode="w", format="table")
    with pytest.raises(Pop3dError, match="match none of the sequence's birds"):
        load_predictions(tmp_path, ["Cam1"], ["452_0107"], ["hd_tail"], 4)
    with pytest.raises(Pop3dError, match="names bird 'nobody'"):
        load_predictions(tmp_path, ["Cam1"], ["452_0107"], ["hd_beak"], 4,
                         mapping={"individuals": {"b1": "nobody"}, "keypoints": {}})
    pred = load_predictions(tmp_path, ["Cam1"], ["452_0107"], ["hd_beak", "hd_nose"], 4,
                            mapping={"individuals": {"b1": "452_0107"}, "keypoints": {}})
    assert np.isfinite(pred.points_px).all()
