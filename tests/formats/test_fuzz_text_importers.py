"""Property: every text importer returns valid data or raises a Pop3dError, never a traceback.

Valid files are mutated (byte flips, truncation, inserted bytes, unicode junk, huge or odd
numbers) and read back. Derandomised (the same cases on every run); about 60 s in all.
benchmarks/fuzz_importers.py runs 400 cases per importer of all of pop3d's readers.
"""

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pop3d
from pop3d._paths import resource_path
from pop3d.mocap.vicon import read_vicon_csv, write_vicon_csv
from pop3d.errors import Pop3dError
from pop3d.fuzzing import JUNK, NUMBERS, mutate
from pop3d.io.csvtable import read_table
from pop3d.io.metadata import read_metadata
from pop3d.io.pipeline_files import (read_custom_features, read_marker_template, read_raw_tracking,
                                     write_custom_features, write_marker_template,
                                     write_raw_tracking)
from pop3d.mocap import MocapData
from pop3d.species import read_species

from pop3d.synth.builder import small_sequence

POS = st.integers(0, 1 << 20)
MUTATION = st.one_of(
    st.tuples(st.just("flip"), POS, st.integers(0, 254)),
    st.tuples(st.just("cut"), POS),
    st.tuples(st.just("insert"), POS, st.binary(min_size=1, max_size=8)),
    st.tuples(st.just("text"), POS, st.text(alphabet=JUNK, min_size=1, max_size=6)),
    st.tuples(st.just("number"), POS, st.sampled_from(NUMBERS)),
    st.tuples(st.sampled_from(["dup-line", "drop-line"]), POS),
)


def _seeds(d: Path) -> dict:
    """name -> (seed file, reader); each reader takes the path of the mutated copy."""
    rng = np.random.default_rng(0)
    out = {"species": (resource_path("species", "pigeon.toml"), read_species)}
    meta = d / "Pop3DMetadata.csv"
    meta.write_text("Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects\n"
                    "1,Trial1,C0001,2,01072022,452_0107;54_0107\n3,Trial3,C0003,1,02072022,47_2806\n")
    out["metadata"] = (meta, read_metadata)
    seq_dir = pop3d.write_sequence(small_sequence(n_frames=4), d / "root")
    trial = seq_dir.name
    out["table"] = (seq_dir / "Annotation" / f"{trial}-Cam1-BBox.csv", read_table)
    out["sequence"] = (seq_dir / "Annotation" / f"{trial}-Cam1-Keypoint2D.csv", "sequence")
    m = MocapData(["452_0107_hd1", "452_0107_hd2"], rng.normal(0, 100, (6, 2, 3)), np.arange(101, 107))
    out["raw-tracking"] = (write_raw_tracking(d / "Raw3DTrackingData.csv", m), read_raw_tracking)
    v = MocapData(["452_0107:hd1", "452_0107:hd2"], rng.normal(0, 100, (6, 2, 3)), np.arange(1, 7))
    out["vicon-csv"] = (write_vicon_csv(d / "trial.csv", v, extra_sections=True), read_vicon_csv)
    out["marker-template"] = (write_marker_template(d / "452_0107.mp", "452_0107",
                                                    {"hd1": [1.5, -2, 3], "hd2": [0, 1, 2]}),
                              read_marker_template)
    out["custom-features"] = (write_custom_features(d / "452_0107.customFeatures.txt", "452_0107",
                                                    {"hd_beak": [10, 0.5, -3]}), read_custom_features)
    n6 = d / "Train-3D.json"
    n6.write_text(json.dumps({"info": {"Keypoints": ["hd_beak", "bp_tail"]}, "Annotations": [
        {"Image-ID": 0, "BirdID": ["452_0107"],
         "Keypoint3D": {"452_0107": {"hd_beak": [517.1, 3122.5, 169.7], "bp_tail": [1, 2, 3]}},
         "CameraData": [{"CamName": "Cam1", "Path": "Train/Cam1/S-F1.jpg",
                         "BBox": {"452_0107": [2807.5, 71.7, 2972.2, 271.0]},
                         "Keypoint2D": {"452_0107": {"hd_beak": [2912.2, 166.1]}}}]}]}))
    out["n6000"] = (n6, pop3d.read_n6000)
    return out


@pytest.fixture(scope="module")
def seeds():
    d = Path(tempfile.mkdtemp(prefix="pop3d-fuzz-"))
    yield d, _seeds(d)
    shutil.rmtree(d, ignore_errors=True)


def _read(seeds, name: str, data: bytes) -> None:
    d, table = seeds
    seed, reader = table[name]
    if reader == "sequence":
        seed.write_bytes(data)
        try:
            pop3d.read_sequence(seed.parent.parent)
        finally:
            seed.write_bytes(seed.with_suffix(".seed").read_bytes())
        return
    target = d / "case" / seed.name
    target.parent.mkdir(exist_ok=True)
    target.write_bytes(data)
    reader(target)


CASES = {"species": 40, "metadata": 60, "table": 60, "sequence": 25, "raw-tracking": 60,
         "vicon-csv": 60, "marker-template": 50, "custom-features": 50, "n6000": 60}


@pytest.mark.parametrize("name", list(CASES))
def test_mutated_files_give_data_or_one_clear_error(seeds, name):
    seed = seeds[1][name][0]
    original = seed.read_bytes()
    if seeds[1][name][1] == "sequence":
        seed.with_suffix(".seed").write_bytes(original)

    @settings(max_examples=CASES[name], derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.lists(MUTATION, min_size=1, max_size=4))
    def check(ops):
        try:
            _read(seeds, name, mutate(original, ops))
        except Pop3dError as exc:
            assert "\n" not in str(exc).strip(), str(exc)

    _read(seeds, name, original)  # the seed itself is valid
    check()


def test_damaged_video_index_sidecar_is_rebuilt(tmp_path, monkeypatch):
    import os
    import random

    from pop3d.fuzzing import random_mutations
    from pop3d.video.index import load_index, sidecar_path
    from pop3d.video.testvideo import write_test_video

    monkeypatch.setenv("POP3D_CACHE_DIR", str(tmp_path / "cache"))
    video = write_test_video(tmp_path / "v.mp4", 6, (64, 48), gop=3)
    load_index(video)
    side = sidecar_path(video)
    original = side.read_bytes()
    for k in range(60):
        side.write_bytes(mutate(original, random_mutations(random.Random(k))))
        os.utime(side)
        assert load_index(video).n_frames == 6
