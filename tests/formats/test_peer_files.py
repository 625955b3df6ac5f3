"""Real files of the peers (tests/data, sources in tests/data/README.md) read by pop3d's readers
and by the peer's own reader (pandas for DeepLabCut, sleap-io for SLEAP): the same numbers.

pop3d reads every HDF5 with h5py in a child process (nothing unpickled); pandas/PyTables is
the reference DeepLabCut itself uses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pop3d.errors import FormatError
from pop3d.qa.prediction_files import (
    read_dlc_csv,
    read_dlc_h5,
    read_prediction_file,
    read_sleap_h5,
)
from pop3d.qa.predictions import load_predictions

DATA = Path(__file__).parents[1] / "data"


def _dlc_peer_arrays(df: pd.DataFrame, individuals, bodyparts):
    """(F, I, J, 2) and (F, I, J) from a DeepLabCut DataFrame as pandas reads it."""
    levels = list(df.columns.names)
    xy = np.full((len(df), len(individuals), len(bodyparts), 2), np.nan)
    lik = np.full(xy.shape[:3], np.nan)
    for col in df.columns:
        d = dict(zip(levels, col))
        i = individuals.index(d.get("individuals", ""))
        j = bodyparts.index(d["bodyparts"])
        if d["coords"] in ("x", "y"):
            xy[:, i, j, "xy".index(d["coords"])] = df[col].to_numpy(dtype=float)
        else:
            lik[:, i, j] = df[col].to_numpy(dtype=float)
    return xy, lik


def test_dlc_collected_data_csv_and_h5_of_deeplabcut_examples():
    """DeepLabCut's openfield example: the CollectedData CSV and the H5 its labelling GUI wrote."""
    csv, h5 = read_dlc_csv(DATA / "dlc_CollectedData_Pranav.csv"), read_dlc_h5(DATA / "dlc_CollectedData_Pranav.h5")
    peer = pd.read_hdf(DATA / "dlc_CollectedData_Pranav.h5")
    assert list(peer.columns.names) == ["scorer", "bodyparts", "coords"]
    assert h5.bodyparts == csv.bodyparts == ["snout", "leftear", "rightear", "tailbase"]
    assert h5.individuals == csv.individuals == [""] and not h5.has_likelihood
    want = [int(Path(p).stem[3:]) for p in peer.index]             # labeled-data/m4s1/img0042.png -> 42
    assert h5.frames.tolist() == csv.frames.tolist() == want and len(want) == 116
    xy, _ = _dlc_peer_arrays(peer, [""], h5.bodyparts)
    np.testing.assert_array_equal(h5.xy, xy)
    np.testing.assert_allclose(csv.xy, xy, rtol=0, atol=1e-9, equal_nan=True)   # CSV text vs binary doubles


def test_dlc_multi_animal_tracks_h5_of_deeplabcut_tests():
    """DeepLabCut's own multi-animal tracks (3 birds + unique body parts, 'single'), table format."""
    path = DATA / "dlc_montblanc_tracks.h5"
    raw = read_prediction_file(path)
    peer = pd.read_hdf(path)
    assert list(peer.columns.names) == ["scorer", "individuals", "bodyparts", "coords"]
    assert raw.individuals == list(dict.fromkeys(peer.columns.get_level_values("individuals")))
    assert raw.individuals == ["bird1", "bird2", "bird3", "single"] and raw.has_likelihood
    assert raw.frames.tolist() == peer.index.tolist()
    xy, lik = _dlc_peer_arrays(peer, raw.individuals, raw.bodyparts)
    np.testing.assert_array_equal(raw.xy, xy)
    np.testing.assert_array_equal(raw.likelihood, lik)
    assert np.isfinite(raw.xy).sum() == 4336                            # not an empty read


def test_dlc_tracks_map_onto_a_sequence_by_name():
    """The real file mapped onto a sequence's birds/keypoints: numbers land where the names say."""
    raw = read_prediction_file(DATA / "dlc_montblanc_tracks.h5")
    pred = load_predictions(DATA / "dlc_montblanc_tracks.h5", ["Cam1"], ["bird2", "bird1"], ["tail", "head"], 200)
    np.testing.assert_array_equal(pred.points_px[0][:180, 0, 1], raw.xy[:, 1, raw.bodyparts.index("head")])
    np.testing.assert_array_equal(pred.points_px[0][:180, 1, 0], raw.xy[:, 0, raw.bodyparts.index("tail")])
    assert np.isnan(pred.points_px[0][180:]).all()


@pytest.mark.parametrize("name", ["centered_pair_matlab", "centered_pair_standard", "legacy_nodims",
                                  "legacy_transpose_false"])
def test_sleap_analysis_h5_in_every_layout(name):
    """sleap-io's analysis H5 fixtures (presets matlab/standard with ``dims``; legacy without)."""
    sio = pytest.importorskip("sleap_io")
    path = DATA / f"sleap_{name}.analysis.h5"
    raw = read_sleap_h5(path)
    labels = sio.load_analysis_h5(str(path))
    theirs = labels.numpy(return_confidence=True)
    assert raw.individuals == [t.name for t in labels.tracks]
    assert raw.bodyparts == labels.skeletons[0].node_names
    assert raw.xy.shape == theirs[..., :2].shape and np.isfinite(raw.xy).any()
    np.testing.assert_allclose(raw.xy, theirs[..., :2], rtol=0, atol=1e-4, equal_nan=True)
    seen = np.isfinite(raw.xy[..., 0])
    np.testing.assert_allclose(raw.likelihood[seen], theirs[..., 2][seen], rtol=0, atol=1e-6)


def test_sleap_standard_and_matlab_presets_give_the_same_predictions():
    a = read_sleap_h5(DATA / "sleap_centered_pair_matlab.analysis.h5")
    b = read_sleap_h5(DATA / "sleap_centered_pair_standard.analysis.h5")
    assert a.xy.shape == (1100, 27, 24, 2)
    np.testing.assert_array_equal(a.xy, b.xy)


@pytest.mark.parametrize("name,shape,tracks", [
    ("predictions_1.2.7_provenance_and_tracking", (101, 2, 13), ["track_0", "track_1"]),
    ("minimal_instance", (1, 2, 2), ["instance_0", "instance_1"])])
def test_sleap_slp_written_by_sleap(name, shape, tracks):
    """A predictions file SLEAP 1.2.7 wrote (tracked) and a labels file (user instances, untracked)."""
    sio = pytest.importorskip("sleap_io")
    path = DATA / f"sleap_{name}.slp"
    raw = read_prediction_file(path)
    labels = sio.load_slp(str(path))
    theirs = labels.numpy(untracked=not labels.tracks, return_confidence=True)
    assert raw.xy.shape[:3] == shape and raw.individuals == tracks
    assert raw.bodyparts == labels.skeletons[0].node_names
    np.testing.assert_array_equal(raw.xy, theirs[..., :2])
    assert raw.frames.tolist() == list(range(shape[0]))


def test_a_truncated_real_h5_names_the_file(tmp_path):
    bad = tmp_path / "cut.h5"
    bad.write_bytes((DATA / "dlc_montblanc_tracks.h5").read_bytes()[:20000])
    with pytest.raises(FormatError, match="cut.h5"):
        read_prediction_file(bad)
