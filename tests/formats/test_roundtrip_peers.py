"""Round-trip matrix with the peers' own readers and writers (the ones that install beside pop3d).

| format | pop3d writes, peer reads | peer writes, pop3d reads |
|---|---|---|
| C3D | ezc3d, ``c3d`` package | ezc3d |
| SLEAP ``.slp`` / analysis H5 | - | sleap-io (``save_slp``, ``save_analysis_h5`` presets matlab and standard) |
| DeepLabCut CSV/H5 | pandas (as DeepLabCut reads), see ``test_roundtrip_dlc.py`` | DeepLabCut's real ``CollectedData`` CSV (tests/data), pandas ``to_hdf`` table format as ``analyze_videos`` writes |
| COCO keypoints | pycocotools | - |

aniposelib needs its own environment: ``benchmarks/bench_roundtrip_aniposelib.py``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pop3d.mocap.c3d import read_c3d, write_c3d
from pop3d.mocap import MocapData
from pop3d.qa.predictions import load_predictions, read_dlc_csv, read_prediction_file

DATA = Path(__file__).parents[1] / "data"


# ----------------------------------------------------------------------------- C3D
def _mocap(first: int, t: int = 40) -> MocapData:
    rng = np.random.default_rng(first)
    pts = rng.uniform(-2000, 2000, (t, 4, 3))
    pts[3:7, 1] = np.nan
    return MocapData(["452_0107:bp1", "452_0107:bp2", "hd1", "LED"], pts, np.arange(first, first + t), 100.0)


@pytest.mark.parametrize("first", [1, 17, 40000])
def test_c3d_written_by_pop3d_reads_in_ezc3d_and_c3d(tmp_path, first):
    import c3d
    import ezc3d

    m = _mocap(first)
    path = write_c3d(tmp_path / "t.c3d", m)
    back = read_c3d(path)
    assert back.labels == m.labels and back.frames.tolist() == m.frames.tolist()
    np.testing.assert_allclose(back.points, m.points, atol=1e-3, equal_nan=True)

    e = ezc3d.c3d(str(path))
    pts = e["data"]["points"][:3].transpose(2, 1, 0)
    seen = e["data"]["meta_points"]["residuals"][0].T >= 0
    np.testing.assert_allclose(pts[seen], m.points[seen], atol=1e-3)
    assert not seen[np.isnan(m.points[..., 0])].any()

    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no analog data"
        r = c3d.Reader(fh)
        assert [s.strip() for s in r.point_labels] == m.labels
        frames = list(r.read_frames())
    assert len(frames) == len(m.frames)
    got = np.stack([f[1][:, :3] for f in frames])
    resid = np.stack([f[1][:, 3] for f in frames])
    ok = resid >= 0
    np.testing.assert_allclose(got[ok], m.points[ok], atol=1e-3)
    assert (~ok == np.isnan(m.points[..., 0])).all()
    if first < 32768:  # the c3d package adds the high word x 65535, not 65536 (its bug)
        assert frames[0][0] == first


def test_c3d_written_by_ezc3d_reads_in_pop3d(tmp_path):
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [120.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("a", "b")
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, 2, 6))
    pts[:3] = np.arange(36, dtype=float).reshape(3, 2, 6)
    c["data"]["points"] = pts
    c.write(str(tmp_path / "e.c3d"))
    back = read_c3d(tmp_path / "e.c3d")
    assert back.rate == 120 and back.labels == ["a", "b"] and back.frames[0] == 1
    np.testing.assert_allclose(back.points, pts[:3].transpose(2, 1, 0), atol=1e-4)


# ----------------------------------------------------------------------------- SLEAP
def _sleap_labels(F=6):
    import sleap_io as sio

    rng = np.random.default_rng(7)
    xy = rng.uniform(0, 900, (F, 2, 3, 2))
    xy[2, 1, 2] = np.nan
    scores = rng.uniform(0.1, 1, (F, 2, 3))
    skel = sio.Skeleton(["hd_beak", "hd_nose", "bp_tail"])
    video = sio.Video(filename="T-Cam1.mp4")
    tracks = [sio.Track("452_0107"), sio.Track("453_0107")]
    frames = [sio.LabeledFrame(video=video, frame_idx=f, instances=[
        sio.PredictedInstance.from_numpy(points_data=xy[f, i], point_scores=scores[f, i], score=1.0,
                                         skeleton=skel, track=tracks[i]) for i in range(2)]) for f in range(F)]
    return sio.Labels(frames), xy, scores


@pytest.mark.parametrize("kind", ["slp", "matlab", "standard"])
def test_sleap_files_written_by_sleap_io_read_in_pop3d(tmp_path, kind):
    import sleap_io as sio

    labels, xy, scores = _sleap_labels()
    path = tmp_path / (f"T-Cam1.{kind}.h5" if kind != "slp" else "T-Cam1.slp")
    if kind == "slp":
        sio.save_slp(labels, str(path))
    else:
        sio.save_analysis_h5(labels, str(path), preset=kind)
    raw = read_prediction_file(path)
    assert raw.individuals == ["452_0107", "453_0107"] and raw.bodyparts == ["hd_beak", "hd_nose", "bp_tail"]
    atol = 1e-4 if kind == "slp" else 0      # .slp stores float32
    np.testing.assert_allclose(raw.xy, xy, atol=atol)
    np.testing.assert_allclose(raw.likelihood[np.isfinite(xy[..., 0])], scores[np.isfinite(xy[..., 0])], atol=1e-6)
    theirs = (sio.load_slp(str(path)) if kind == "slp" else sio.load_analysis_h5(str(path))).numpy()
    np.testing.assert_allclose(raw.xy, theirs, atol=1e-6)
    pred = load_predictions(path, ["Cam1"], ["452_0107", "453_0107"], ["hd_beak", "hd_nose", "bp_tail"], 6)
    np.testing.assert_allclose(pred.points_px[0], xy, atol=atol)


# ----------------------------------------------------------------------------- DeepLabCut
def test_real_dlc_collected_data_csv():
    """DeepLabCut's own CollectedData (sleap-io's test project): 3 row-label columns, 'single' animal."""
    path = DATA / "dlc_CollectedData_JohnDoe.csv"
    raw = read_dlc_csv(path)
    peer = pd.read_csv(path, header=[0, 1, 2, 3], index_col=[0, 1, 2])
    assert raw.frames.tolist() == [424, 1081, 4583]
    assert raw.individuals == [f"pup{i}" for i in range(1, 8)] + ["single"]
    for ind in ("pup1", "pup2", "single"):
        parts = list(dict.fromkeys(peer[("JohnDoe", ind)].columns.get_level_values(0)))
        i = raw.individuals.index(ind)
        for part in parts:
            j = raw.bodyparts.index(part)
            np.testing.assert_array_equal(raw.xy[:, i, j, 0], peer[("JohnDoe", ind, part, "x")].to_numpy())
            np.testing.assert_array_equal(raw.xy[:, i, j, 1], peer[("JohnDoe", ind, part, "y")].to_numpy())


def test_dlc_multi_animal_predictions_h5_as_analyze_videos_writes_it(tmp_path):
    """DeepLabCut writes predictions with ``DataFrame.to_hdf(..., format="table")``: read with h5py."""
    rng = np.random.default_rng(2)
    cols = pd.MultiIndex.from_product([["DLC_resnet50_pigeonsShuffle1_50000"], ["ind1", "ind2"],
                                       ["hd_beak", "bp_tail"], ["x", "y", "likelihood"]],
                                      names=["scorer", "individuals", "bodyparts", "coords"])
    df = pd.DataFrame(rng.uniform(0, 1000, (30, 12)), columns=cols)
    df.iloc[3, 4] = np.nan
    path = tmp_path / "T-Cam2DLC_resnet50_pigeonsShuffle1_50000_el.h5"
    df.to_hdf(path, key="df_with_missing", format="table", mode="w")
    raw = read_prediction_file(path)
    back = pd.read_hdf(path)
    assert raw.frames.tolist() == back.index.tolist() and raw.individuals == ["ind1", "ind2"]
    np.testing.assert_array_equal(raw.xy[..., 0], back.xs("x", level="coords", axis=1).to_numpy().reshape(30, 2, 2))
    np.testing.assert_array_equal(raw.likelihood,
                                  back.xs("likelihood", level="coords", axis=1).to_numpy().reshape(30, 2, 2))


# ----------------------------------------------------------------------------- COCO
def test_coco_export_reads_in_pycocotools(tmp_path):
    from pycocotools.coco import COCO

    from pop3d.export.coco import read_coco_keypoints
    from pop3d.export.demo import write_demo_sequence
    from pop3d.export.loading import load_sources
    from pop3d.export.records import CropSettings
    from pop3d.export.run import ExportOptions, run_export
    from pop3d.export.select import SelectOptions

    write_demo_sequence(tmp_path / "ds", n_frames=6, n_birds=2, videos=False)
    opt = ExportOptions("coco", tmp_path / "coco", SelectOptions(crop=False, split_block=3, max_overlap=None),
                        CropSettings(margin=0.3, size=96), images=None)
    run_export(load_sources(tmp_path / "ds"), opt, progress=False)
    ann = tmp_path / "coco" / "annotations.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coco = COCO(str(ann))
    kps = np.array([a["keypoints"] for a in coco.loadAnns(coco.getAnnIds())], dtype=float).reshape(-1, 9, 3)
    ours = np.array([r["keypoints"] for r in read_coco_keypoints(ann)])
    labelled = kps[..., 2] > 0
    assert ours.shape[0] == kps.shape[0] and labelled.any()
    np.testing.assert_array_equal(np.isfinite(ours[..., 0]), labelled)
    np.testing.assert_allclose(ours[labelled], kps[..., :2][labelled], atol=1e-9)
