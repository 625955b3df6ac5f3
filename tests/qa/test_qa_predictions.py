"""Prediction readers: DLC CSV/H5 (single and multi-animal), SLEAP H5, 3D-POP layout."""

from __future__ import annotations

import h5py
import numpy as np
import pandas as pd
import pytest

from pop3d.errors import FormatError, Pop3dError
from pop3d.qa.predictions import (load_predictions, read_dlc_csv, read_prediction_file,
                                  read_sleap_h5)

BIRDS = ("452_0107", "484_0107")
KPS = ("hd_beak", "hd_nose", "bp_tail")
CAMS = ("Cam1", "Cam2")
F = 6


def _truth(seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 3840, (F, 2, 3, 2))
    lik = rng.uniform(0, 1, (F, 2, 3))
    return xy, lik


def _dlc_frame(xy, lik, individuals, parts, frames=None):
    cols, data = [], []
    for i, ind in enumerate(individuals):
        for j, part in enumerate(parts):
            for k, coord in enumerate(("x", "y", "likelihood")):
                key = ("DLC_resnet50", ind, part, coord) if ind else ("DLC_resnet50", part, coord)
                cols.append(key)
                data.append(xy[:, i, j, k] if k < 2 else lik[:, i, j])
    names = ["scorer", "individuals", "bodyparts", "coords"] if individuals[0] else \
        ["scorer", "bodyparts", "coords"]
    index = np.arange(xy.shape[0]) if frames is None else frames
    return pd.DataFrame(np.array(data).T, index=index,
                        columns=pd.MultiIndex.from_tuples(cols, names=names))


def test_dlc_multi_animal_csv_and_h5(tmp_path):
    xy, lik = _truth()
    xy[2, 1, 0] = np.nan
    df = _dlc_frame(xy, lik, BIRDS[::-1], ["beak", "nose", "tail"])   # reversed individuals
    df.to_csv(tmp_path / "T-Cam1-DLC.csv")
    df.to_hdf(tmp_path / "T-Cam2DLC_resnet50.h5", key="df_with_missing")
    pred = load_predictions(tmp_path, CAMS, BIRDS, KPS, F)
    assert pred.points_px.shape == (2, F, 2, 3, 2) and pred.likelihood.shape == (2, F, 2, 3)
    for c in range(2):
        np.testing.assert_allclose(pred.points_px[c, :, 0], xy[:, 1])     # bird 0 = file's 2nd
        np.testing.assert_allclose(pred.points_px[c, :, 1], xy[:, 0])
        expected = np.where(np.isfinite(xy[:, 1, :, 0]), lik[:, 1], np.nan)
        np.testing.assert_allclose(pred.likelihood[c, :, 0], expected)   # missing point: NaN
    assert np.isnan(pred.likelihood[0, 2, 0, 0])
    assert not any("no likelihood" in p for p in pred.problems)


def test_dlc_single_animal_csv_with_image_index(tmp_path):
    xy, lik = _truth(1)
    frames = [f"labeled-data/v/img{i:04d}.png" for i in range(F)]
    df = _dlc_frame(xy[:, :1], lik[:, :1], [""], ["hd_beak", "hd_nose", "bp_tail"], frames)
    df.to_csv(tmp_path / "x.csv")
    raw = read_dlc_csv(tmp_path / "x.csv")
    np.testing.assert_array_equal(raw.frames, np.arange(F))
    pred = load_predictions(tmp_path / "x.csv", ["Cam1"], BIRDS[:1], KPS, F)
    np.testing.assert_allclose(pred.points_px[0, :, 0], xy[:, 0])
    with pytest.raises(Pop3dError, match="mapping file"):
        load_predictions(tmp_path / "x.csv", ["Cam1"], BIRDS, KPS, F)
    pred = load_predictions(tmp_path / "x.csv", ["Cam1"], BIRDS, KPS, F,
                            mapping={"individuals": {"*": "484_0107"}, "keypoints": {}})
    assert np.isnan(pred.points_px[0, :, 0]).all()
    np.testing.assert_allclose(pred.points_px[0, :, 1], xy[:, 0])


def _write_sleap(path, xy, lik, nodes, tracks, matlab=True):
    with h5py.File(path, "w") as f:
        arr = xy.transpose(1, 3, 2, 0) if matlab else xy.transpose(0, 2, 3, 1)   # (I,2,J,F)/(F,J,2,I)
        f["tracks"] = arr
        f["point_scores"] = lik.transpose(1, 2, 0) if matlab else lik.transpose(0, 2, 1)
        f["node_names"] = np.array([n.encode() for n in nodes])
        f["track_names"] = np.array([t.encode() for t in tracks])


@pytest.mark.parametrize("matlab", [True, False])
def test_sleap_analysis_h5(tmp_path, matlab):
    xy, lik = _truth(2)
    _write_sleap(tmp_path / "s-Cam2.analysis.h5", xy, lik, ["beak", "nose", "tail"], list(BIRDS), matlab)
    raw = read_sleap_h5(tmp_path / "s-Cam2.analysis.h5")
    assert raw.xy.shape == (F, 2, 3, 2)
    pred = load_predictions(tmp_path, CAMS, BIRDS, KPS, F)
    np.testing.assert_allclose(pred.points_px[1], xy)
    np.testing.assert_allclose(pred.likelihood[1], lik)
    assert np.isnan(pred.points_px[0]).all()
    assert any("Cam1: no prediction file" in p for p in pred.problems)


def test_keypoint2d_layout_and_problems(tmp_path):
    xy, _ = _truth(3)
    cols = {"frame": np.arange(4)}
    for b, bird in enumerate(BIRDS):
        for j, kp in enumerate(KPS[:2]):
            cols[f"{bird}_{kp}_x"] = xy[:4, b, j, 0]
            cols[f"{bird}_{kp}_y"] = xy[:4, b, j, 1]
    pd.DataFrame(cols).to_csv(tmp_path / "T-Cam1-Keypoint2D.csv")
    pred = load_predictions(tmp_path, CAMS, BIRDS, KPS, F)
    np.testing.assert_allclose(pred.points_px[0, :4, :, :2], xy[:4, :, :2])
    assert np.isnan(pred.points_px[0, 4:]).all()             # fewer frames than the video
    assert (pred.likelihood[0, :4, :, :2] == 1).all()
    text = " | ".join(pred.problems)
    assert "4 of 6 frames" in text and "no likelihood" in text and "all-NaN" in text


def test_unknown_names_and_mapping_file(tmp_path):
    xy, lik = _truth(4)
    _dlc_frame(xy, lik, ["a", "b"], ["Beak", "snout", "tail"]).to_csv(tmp_path / "p-Cam1.csv")
    pred = load_predictions(tmp_path, CAMS, BIRDS, KPS, F)
    assert any("matched by order" in p for p in pred.problems)
    assert any("'snout' matches none" in p for p in pred.problems)
    np.testing.assert_allclose(pred.points_px[0, :, :, 0], xy[:, :, 0])       # Beak -> hd_beak
    assert np.isnan(pred.points_px[0, :, :, 1]).all()
    (tmp_path / "map.yaml").write_text("individuals: {a: '484_0107', b: '452_0107'}\n"
                                       "keypoints: {snout: hd_nose}\n")
    pred = load_predictions(tmp_path, CAMS, BIRDS, KPS, F, mapping=tmp_path / "map.yaml")
    np.testing.assert_allclose(pred.points_px[0, :, 1], xy[:, 0])
    np.testing.assert_allclose(pred.points_px[0, :, 0, 1], xy[:, 1, 1])


def test_bad_files(tmp_path):
    (tmp_path / "bad.txt").write_text("x")
    with pytest.raises(FormatError, match="unknown prediction file type"):
        read_prediction_file(tmp_path / "bad.txt")
    (tmp_path / "k-Cam1.csv").write_text(",frame,foo_x\n0,0,1\n")
    with pytest.raises(FormatError, match="no column matches"):
        load_predictions(tmp_path / "k-Cam1.csv", CAMS, BIRDS, KPS, F)
    with pytest.raises(Pop3dError, match="not found"):
        load_predictions(tmp_path / "nothing", CAMS, BIRDS, KPS, F)
    (tmp_path / "empty").mkdir()
    with pytest.raises(Pop3dError, match="no prediction file"):
        load_predictions(tmp_path / "empty", CAMS, BIRDS, KPS, F)


@pytest.mark.parametrize("text,match", [
    ("\ufeff", "first cell is not 'scorer'"),
    ("scorer,s,s\nbodyparts,a,a\ncoords,x,y\n0,1.5,oops\n", r"line 4, column 3: 'oops' is not a number"),
    ("scorer,s,s\nbodyparts,a,a\ncoords,x,y\n0,1,2,3,4\n", "data rows have 5 fields"),
    ("scorer,s,s\nbodyparts,a,a\ncoords,x,y\n0,1,2\n1,1,2,3\n", "not a readable DeepLabCut CSV"),
    ("scorer,s,s\nbodyparts,a,a\n", "header rows must be scorer"),
])
def test_dlc_csv_bad_files_are_one_line(tmp_path, text, match):
    path = tmp_path / "p-Cam1.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(FormatError, match=match) as info:
        read_dlc_csv(path)
    assert "\n" not in str(info.value)


def test_dlc_csv_blank_lines_and_line_separator(tmp_path):
    path = tmp_path / "p-Cam1.csv"
    path.write_text("scorer,s,s\nbodyparts,a\u2028b,a\u2028b\ncoords,x,y\n0,1,2\n\n3,4,5\n", encoding="utf-8")
    raw = read_dlc_csv(path)
    assert raw.frames.tolist() == [0, 3] and raw.bodyparts == ["a\u2028b"]
    np.testing.assert_array_equal(raw.xy[:, 0, 0], [[1, 2], [4, 5]])


@pytest.mark.parametrize("labels", [
    ["5", "0", "3", "1", "9", "2"],                      # shuffled frame numbers, one outside F
    ["img0005.png", "img0000.png", "img0003.png", "img0001.png", "img0009.png", "img0002.png"],
    ["٥", "0", "3", "1", "9", "2"],                      # a non-ASCII digit: read by the general path
])
def test_dlc_csv_rows_land_on_their_frames(tmp_path, labels):
    """Digit labels (the fast path), image names and other labels give the same frames; rows in any
    order land on their frame, a row outside the sequence is dropped, missing frames stay NaN."""
    xy, lik = _truth(4)
    df = _dlc_frame(xy, lik, BIRDS, ["beak", "nose", "tail"])
    df.index = labels
    df.to_csv(tmp_path / "T-Cam1-DLC.csv")
    pred = load_predictions(tmp_path / "T-Cam1-DLC.csv", CAMS[:1], BIRDS, KPS, F)
    frames = [5, 0, 3, 1, 9, 2]
    for row, f in enumerate(frames):
        if f < F:
            np.testing.assert_array_equal(pred.points_px[0, f], xy[row])
            np.testing.assert_array_equal(pred.likelihood[0, f], lik[row])
    assert np.isnan(pred.points_px[0, 4]).all() and np.isnan(pred.likelihood[0, 4]).all()
    assert any("outside frames" in p for p in pred.problems)


def test_files_read_two_at_a_time_equal_one_after_the_other(tmp_path):
    from pop3d.qa.predictions import _read_files

    cams = ("Cam1", "Cam2", "Cam3", "Cam4")
    files = {}
    for c, cam in enumerate(cams):
        xy, lik = _truth(10 + c)
        files[cam] = tmp_path / f"T-{cam}-DLC.csv"
        _dlc_frame(xy, lik, BIRDS, ["beak", "nose", "tail"]).to_csv(files[cam])
    together = _read_files(files, BIRDS, KPS)
    assert list(together) == list(cams)
    for cam, p in files.items():
        alone = read_prediction_file(p, BIRDS, KPS)
        np.testing.assert_array_equal(together[cam].xy, alone.xy)
        np.testing.assert_array_equal(together[cam].likelihood, alone.likelihood)
        np.testing.assert_array_equal(together[cam].frames, alone.frames)
    files["Cam2"].write_text("not,a,dlc\n")
    files["Cam3"].write_text("")
    with pytest.raises(FormatError, match="Cam2"):  # the first bad file in camera order, as read alone
        _read_files(files, BIRDS, KPS)
