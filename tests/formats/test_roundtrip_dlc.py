"""DeepLabCut round trips: pop3d writes -> pop3d reads (h5py, no pandas) and the peers read -> same numbers.

Peer: pandas as DeepLabCut itself reads its files (``pd.read_hdf``, ``pd.read_csv``
with header/index levels).
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from pop3d.export.demo import write_demo_sequence
from pop3d.export.dlc import dlc_table, read_dlc_labels, write_dlc_predictions, write_dlc_tables
from pop3d.export.loading import load_sources
from pop3d.export.records import CropSettings
from pop3d.export.run import ExportOptions, run_export
from pop3d.export.select import SelectOptions
from pop3d.qa.predictions import read_dlc_csv, read_dlc_h5, read_prediction_file

warnings.filterwarnings("ignore", category=pd.errors.PerformanceWarning)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    write_demo_sequence(root, n_frames=12, n_birds=2, videos=False)
    sources = load_sources(root)
    out = {}
    for crop in (False, True):
        opt = ExportOptions("dlc", root / f"dlc{int(crop)}", SelectOptions(crop=crop, split_block=6,
                                                                           max_overlap=None),
                            CropSettings(margin=0.3, size=96), images=None)
        run_export(sources, opt, progress=False)
        out[crop] = sorted((root / f"dlc{int(crop)}" / "labeled-data").glob("*/CollectedData_pop3d.h5"))
    return out


def _as_array(df: pd.DataFrame, raw) -> np.ndarray:
    """pandas' DataFrame in RawPredictions order: (N, I, J, 2)."""
    names = list(df.columns.names)
    inds = list(dict.fromkeys(df.columns.get_level_values("individuals"))) if "individuals" in names else [""]
    out = np.full((len(df), len(inds), len(raw.bodyparts), 2), np.nan)
    for (i, ind) in enumerate(inds):
        for j, part in enumerate(raw.bodyparts):
            for k, c in enumerate("xy"):
                key = (df.columns.get_level_values(0)[0],) + ((ind,) if ind else ()) + (part, c)
                out[:, i, j, k] = df[key].to_numpy()
    return out


@pytest.mark.parametrize("crop", [False, True])
def test_pop3d_reads_its_own_dlc_export(exported, crop):
    assert exported[crop]
    for h5 in exported[crop]:
        peer = pd.read_hdf(h5)                       # DeepLabCut's own reader
        levels = peer.columns.nlevels
        peer_csv = pd.read_csv(h5.with_suffix(".csv"), header=list(range(levels)), index_col=[0, 1, 2])
        for raw in (read_dlc_h5(h5), read_dlc_csv(h5.with_suffix(".csv")),
                    read_prediction_file(h5.with_suffix(".csv"))):
            want = _as_array(peer, raw)
            np.testing.assert_allclose(raw.xy, want, atol=1e-9)
            np.testing.assert_allclose(_as_array(peer_csv, raw), want, atol=1e-9)
            names = [f.rsplit("/", 1)[-1] for f in peer.index.get_level_values(2)]
            assert raw.frames.tolist() == [int(n[3:9]) for n in names]
            assert not raw.has_likelihood
        back = read_dlc_labels(h5)                   # h5py, not pd.read_hdf
        assert back.index.equals(peer.index) and back.columns.equals(peer.columns)
        np.testing.assert_allclose(back.to_numpy(), peer.to_numpy(), atol=0)


@pytest.mark.parametrize("suffix", [".csv", ".h5"])
def test_detector_predictions_have_dlc_row_index(tmp_path, suffix):
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 900, (7, 2, 3, 2))
    xy[2, 1] = np.nan
    lik = rng.uniform(0, 1, (7, 2, 3))
    lik[2, 1] = np.nan
    path = write_dlc_predictions(tmp_path / f"T-Cam1-DLC{suffix}", xy, lik, ["b1", "b2"], ["beak", "nose", "tail"])
    peer = pd.read_hdf(path) if suffix == ".h5" else pd.read_csv(path, header=[0, 1, 2, 3], index_col=0)
    assert peer.index.tolist() == list(range(7))
    raw = read_prediction_file(path)
    assert raw.frames.tolist() == list(range(7)) and raw.individuals == ["b1", "b2"] and raw.has_likelihood
    np.testing.assert_allclose(raw.xy, xy, atol=1e-4)
    np.testing.assert_allclose(raw.likelihood, lik, atol=1e-4)
    np.testing.assert_allclose(peer.to_numpy().reshape(7, 2, 3, 3)[..., :2], xy, atol=1e-4)


def test_single_column_row_labels_and_table_format(tmp_path):
    values = np.arange(3 * 2 * 2, dtype=float).reshape(3, 2, 2)
    df = dlc_table(values, [f"labeled-data/v/img{f:04d}.png" for f in (4, 9, 12)], "s", ["a", "b"])
    write_dlc_tables(df, tmp_path / "CollectedData_s", h5_format="table")
    for p in (tmp_path / "CollectedData_s.h5", tmp_path / "CollectedData_s.csv"):
        raw = read_prediction_file(p)
        assert raw.frames.tolist() == [4, 9, 12] and raw.individuals == [""]
        np.testing.assert_array_equal(raw.xy[:, 0], values)
