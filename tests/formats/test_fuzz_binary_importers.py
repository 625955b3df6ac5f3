"""Fuzzing the binary and peer-format importers with mutated valid files.

Each importer must return valid data or raise a Pop3dError (one line naming the
file), never another exception and never crash the process (HDF5 and ezc3d run
in a guarded child). Derandomised, so a failure is reproducible.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pop3d.mocap.c3d import read_c3d, write_c3d
from pop3d.calib.formats import read_anipose_toml, write_anipose_toml
from pop3d.camera import Camera
from pop3d.errors import Pop3dError
from pop3d.mocap import MocapData
from pop3d.pickles import dumps_pickle, loads_pickle
from pop3d.qa.predictions import read_prediction_file

# 20 cases per importer in the suite (the guarded H5/C3D parses start a child interpreter each);
# benchmarks/bench_fuzz_binary_importers.py runs 400
FUZZ = settings(derandomize=True, max_examples=20, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

MUTATIONS = st.tuples(
    st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=6),
    st.one_of(st.none(), st.floats(0, 1)),                       # truncate at this fraction
    st.one_of(st.none(), st.binary(min_size=1, max_size=8)),     # insert these bytes
)


def _mutate(data: bytes, mutation) -> bytes:
    flips, cut, insert = mutation
    out = bytearray(data)
    for where, byte in flips:
        out[int(where * len(out))] = byte
    if insert is not None:
        at = int(flips[0][0] * len(out))
        out[at:at] = insert
    if cut is not None:
        out = out[: int(cut * len(out))]
    return bytes(out)


def _total(read, path):
    """Valid data or a one-line Pop3dError; anything else fails the test."""
    try:
        return read(path)
    except Pop3dError as exc:
        assert "\n" not in str(exc), str(exc)
        return None


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    import sleap_io as sio

    root = tmp_path_factory.mktemp("seeds")
    rng = np.random.default_rng(1)
    out = {"pickle": dumps_pickle((np.eye(3) * 1800.0, rng.normal(size=(1, 5))))}
    m = MocapData(["bp1", "bp2", "LED"], rng.uniform(-900, 900, (30, 3, 3)), np.arange(5, 35), 100.0)
    out["c3d"] = write_c3d(root / "s.c3d", m).read_bytes()
    cols = pd.MultiIndex.from_product([["DLC"], ["b1", "b2"], ["beak", "tail"], ["x", "y", "likelihood"]],
                                      names=["scorer", "individuals", "bodyparts", "coords"])
    df = pd.DataFrame(rng.uniform(0, 900, (12, 12)), columns=cols)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        df.to_hdf(root / "t.h5", key="df_with_missing", format="table", mode="w")
        df.to_hdf(root / "f.h5", key="df_with_missing", mode="w")
    out["dlc_table_h5"] = (root / "t.h5").read_bytes()
    out["dlc_fixed_h5"] = (root / "f.h5").read_bytes()
    out["dlc_csv"] = df.to_csv().encode()
    skel = sio.Skeleton(["beak", "tail"])
    video = sio.Video(filename="v.mp4")
    track = sio.Track("b1")
    labels = sio.Labels([sio.LabeledFrame(video=video, frame_idx=f, instances=[sio.PredictedInstance.from_numpy(
        points_data=rng.uniform(0, 900, (2, 2)), point_scores=np.ones(2), score=1.0, skeleton=skel, track=track)])
        for f in range(5)])
    sio.save_analysis_h5(labels, str(root / "a.h5"))
    out["sleap_h5"] = (root / "a.h5").read_bytes()
    cam = Camera(np.array([[1000.0, 0, 640], [0, 1000, 360], [0, 0, 1]]), np.zeros(5), [0.1, 0.2, 0.3],
                 [1.0, 2.0, 3000.0], (1280, 720), "Cam1")
    out["toml"] = write_anipose_toml(root / "c.toml", [cam]).read_bytes()
    return out


@FUZZ
@given(mutation=MUTATIONS)
def test_fuzz_pickle(seeds, mutation):
    try:
        loads_pickle(_mutate(seeds["pickle"], mutation), "K.p")
    except Pop3dError as exc:
        assert "\n" not in str(exc)


@pytest.mark.parametrize("kind,name,reader", [
    ("c3d", "m.c3d", read_c3d),
    ("dlc_table_h5", "p-Cam1.h5", read_prediction_file),
    ("dlc_fixed_h5", "p-Cam1.h5", read_prediction_file),
    ("sleap_h5", "p-Cam1.analysis.h5", read_prediction_file),
    ("dlc_csv", "p-Cam1.csv", read_prediction_file),
    ("toml", "calibration.toml", read_anipose_toml),
])
def test_fuzz_file_importers(seeds, tmp_path, kind, name, reader):
    path = tmp_path / name

    @FUZZ
    @given(mutation=MUTATIONS)
    def run(mutation):
        path.write_bytes(_mutate(seeds[kind], mutation))
        _total(reader, path)

    run()
