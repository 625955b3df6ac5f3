"""Pose variation (plane normals) and accuracy metrics."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.errors import Pop3dError
from pop3d.qa.metrics import keypoint_metrics, pck, rmse
from pop3d.qa.posevar import plane_normals, pose_variation
from pop3d.species import default_species

SP = default_species()


def _pose(F=1, B=1):
    pts = np.zeros((F, B, SP.n_points, 3))
    i = SP.point_index
    # head plane horizontal: beak at origin, eyes behind it, left at +y
    pts[:, :, i("hd_beak")] = [0, 0, 200]
    pts[:, :, i("hd_leftEye")] = [-20, 10, 200]
    pts[:, :, i("hd_rightEye")] = [-20, -10, 200]
    # body plane vertical (bird standing on its tail)
    pts[:, :, i("bp_tail")] = [0, 0, 100]
    pts[:, :, i("bp_leftShoulder")] = [0, 30, 200]
    pts[:, :, i("bp_rightShoulder")] = [0, -30, 200]
    return pts


def test_plane_normals_known_geometry():
    pts = _pose()
    n = plane_normals(pts, SP, "hd_beak", "hd_leftEye", "hd_rightEye")
    # (-20,10,0) x (-20,-10,0) = (0, 0, 400): +z
    np.testing.assert_allclose(n[0, 0], [0, 0, 1], atol=1e-12)
    res = pose_variation(pts, SP)
    np.testing.assert_allclose(np.degrees(res["head"].angles[0, 0]), [90, 90, 0], atol=1e-9)
    nb = res["body"].normals[0, 0]
    np.testing.assert_allclose(abs(nb[0]), 1, atol=1e-12)          # normal along world x
    assert res["head"].unique_orientations == 1


def test_unique_orientations_count_bins():
    F = 50
    pts = _pose(F)
    i = SP.point_index
    # rotate the head about world x by 0..49 degrees in 1-degree steps (+0.5 to sit mid-bin)
    a = np.radians(np.arange(F) + 0.5)
    for name in ("hd_beak", "hd_leftEye", "hd_rightEye"):
        p = pts[:, 0, i(name)].copy()
        pts[:, 0, i(name), 1] = np.cos(a) * p[:, 1] - np.sin(a) * (p[:, 2] - 200)
        pts[:, 0, i(name), 2] = 200 + np.sin(a) * p[:, 1] + np.cos(a) * (p[:, 2] - 200)
    pts[3, 0, i("hd_beak")] = np.nan
    res = pose_variation(pts, SP)
    assert res["head"].n_valid == F - 1
    assert res["head"].unique_orientations == F - 1
    assert res["head"].histograms[2].sum() == F - 1
    assert res["head"].summary()["angle_z_deg"]["max"] == pytest.approx(49.5)
    with pytest.raises(Pop3dError, match="no point"):
        pose_variation(pts, SP, planes={"x": ("hd_beak", "nope", "hd_nose")})


def test_rmse_and_pck():
    err = np.array([[1.0, 3.0], [np.nan, 4.0], [1.0, 0.0]])
    per, overall = rmse(err)
    np.testing.assert_allclose(per, [1.0, np.sqrt(25 / 3)])
    assert overall == pytest.approx(np.sqrt((1 + 9 + 16 + 1 + 0) / 5))
    width = np.array([100.0, 100.0, 20.0])
    p = pck(err, width)                      # rel errors: [.01,.03],[nan,.04],[.05,0]
    np.testing.assert_allclose(p[0], [0.5, 1.0])   # < 0.05 strictly
    np.testing.assert_allclose(p[1], [1.0, 1.0])


def test_keypoint_metrics_2d_and_3d():
    rng = np.random.default_rng(0)
    truth = rng.uniform(0, 1000, (40, 3, 2))
    pred = truth + rng.normal(0, 2, truth.shape)
    pred[0, 0] = np.nan
    m = keypoint_metrics(pred, truth, ["a", "b", "c"], bbox_width=np.full(40, 200.0))
    assert m.unit == "px" and m.n.tolist() == [39, 40, 40]
    assert 1.5 < m.rmse_overall < 4 and (m.pck10 >= m.pck05).all()
    d = m.as_dict()
    assert set(d["keypoints"]) == {"a", "b", "c"} and "pck05" in d["keypoints"]["a"]
    m3 = keypoint_metrics(rng.normal(size=(5, 2, 3)), np.zeros((5, 2, 3)), ["x", "y"])
    assert m3.unit == "mm" and m3.pck05 is None
    with pytest.raises(Pop3dError, match="differs"):
        keypoint_metrics(np.zeros((2, 2)), np.zeros((3, 2)), ["a", "b"])


def test_unique_orientations_match_numpy_unique_rows():
    """The one-key count equals np.unique(axis=0) on the binned angle triples (random poses, many
    pairs that share one or two of the three bins)."""
    rng = np.random.default_rng(3)
    pts = _pose(F=400, B=3) + rng.normal(0, 4.0, (400, 3, SP.n_points, 3))
    pts[rng.random((400, 3)) < 0.1, SP.point_index("hd_beak")] = np.nan
    for bin_deg in (1.0, 5.0, 30.0):
        res = pose_variation(pts, SP, bin_deg=bin_deg)
        for pv in res.values():
            flat = np.degrees(pv.angles.reshape(-1, 3))
            bins = np.floor(flat[np.isfinite(flat).all(-1)] / bin_deg).astype(np.int64)
            want = np.unique(bins, axis=0).shape[0]
            assert pv.unique_orientations == want
            assert 1 < want < pv.n_valid or bin_deg == 1.0
