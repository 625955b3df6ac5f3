"""Propagation: 3D, 2D with distortion, visibility, published boxes, CSV/npz output."""

import numpy as np
import pytest
from pipeline_rig import cv_project, rig

from pop3d.bbox import published_bbox
from pop3d.geometry import rodrigues_to_matrix
from pop3d.io.csvtable import read_table
from pop3d.io._fastcsv import encode_rows
from pop3d.pipeline.outputs import annotation_paths, read_propagation_npz, write_annotation, write_propagation_npz
from pop3d.pipeline.poses import PoseSeries
from pop3d.pipeline.propagate import body_points, propagate, world_points
from pop3d.species import default_species


@pytest.fixture(scope="module")
def setup():
    sp = default_species()
    rng = np.random.default_rng(0)
    F, B = 40, 3
    birds = [f"{i}_0107" for i in (5, 17, 402)]
    R = rodrigues_to_matrix(rng.normal(0, 1, (F, B, 2, 3)))
    t = np.stack([rng.uniform(-900, 900, (F, B, 2)), rng.uniform(-300, 1700, (F, B, 2)),
                  rng.uniform(100, 250, (F, B, 2))], -1)
    t[5:8, 1, 1] = np.nan  # head of bird 2 missing
    R[5:8, 1, 1] = np.nan
    t[:, 2, :, 0] = np.linspace(-900, 6000, F)[:, None]  # bird 3 walks out of Cam1's view
    poses = PoseSeries(birds, ["bp", "hd"], np.arange(F, dtype=float), R, t, np.zeros((F, B, 2)),
                       np.full((F, B, 2), 4))
    mk = {b: {m: rng.normal(0, 20, 3) for body in sp.bodies for m in body.markers} for b in birds}
    kp = {b: {f"{b}_{k}": rng.normal(0, 60, 3) for k in sp.keypoint_names} for b in birds}
    del kp[birds[0]][f"{birds[0]}_hd_nose"]
    bp = body_points(sp, birds, mk, kp)
    cams = rig()
    return sp, poses, bp, cams, propagate(poses, bp, sp, cams)


def test_world_points_follow_poses(setup):
    sp, poses, bp, _, prop = setup
    X = prop.points3d
    f, b, p = 3, 1, sp.point_index("hd_beak")
    k = sp.point_body[p]
    assert np.allclose(X[f, b, p], poses.R[f, b, k] @ bp[b, p] + poses.t[f, b, k])
    assert np.isnan(X[5:8, 1, sp.body_point_index("hd")]).all()
    assert np.isfinite(X[5:8, 1, sp.body_point_index("bp")]).all()
    assert np.isnan(X[:, 0, sp.point_index("hd_nose")]).all()  # not in the template


def test_2d_equals_opencv_where_visible(setup):
    sp, poses, bp, cams, prop = setup
    for c, cam in enumerate(cams):
        ref = cv_project(cam, prop.points3d.reshape(-1, 3)).reshape(prop.points2d[c].shape)
        v = prop.visible[c]
        assert np.abs(prop.points2d[c][v] - ref[v]).max() < 1e-6
        assert np.isnan(prop.points2d[c][~v]).all()
        W, H = cam.size
        inside = (ref[..., 0] >= 0) & (ref[..., 0] <= W) & (ref[..., 1] >= 0) & (ref[..., 1] <= H)
        assert np.array_equal(v, inside & np.isfinite(ref).all(-1))
    assert not prop.visible[0, -1, 2].any() and prop.visible[0, 0, 2].all()


def test_boxes_follow_published_rule(setup):
    sp, _, _, cams, prop = setup
    for c, cam in enumerate(cams):
        raw = cv_project(cam, prop.points3d.reshape(-1, 3)).reshape(prop.points2d[c].shape)
        ref = published_bbox(raw, sp.point_is_marker)
        assert np.allclose(prop.bbox[c], ref, equal_nan=True, atol=1e-6)
    # forward fill while the head is missing
    assert np.allclose(prop.bbox[:, 5:8, 1], prop.bbox[:, 4:5, 1])


def test_clamped_boxes_stay_in_image(setup):
    sp, poses, bp, cams, _ = setup
    prop = propagate(poses, bp, sp, cams, clamp=True)
    W, H = cams[0].size
    b = prop.bbox
    ok = np.isfinite(b[..., 0])
    assert (b[..., 0][ok] + b[..., 2][ok] <= W + 1e-9).all() and (b[..., 1][ok] + b[..., 3][ok] <= H + 1e-9).all()


def test_float32_output_within_1e3_px(setup):
    sp, poses, bp, cams, prop = setup
    p32 = propagate(poses, bp, sp, cams, dtype=np.float32)
    assert p32.points2d.dtype == np.float32
    assert np.nanmax(np.abs(p32.points2d - prop.points2d)) < 1e-3


def test_csv_encoder_matches_printf():
    rng = np.random.default_rng(5)
    v = rng.normal(0, 3000, (50, 7))
    v[rng.random(v.shape) < 0.2] = np.nan
    v[0, :4] = [0.0, -1e-9, 1234567.0000004, -0.5]
    lines = encode_rows(v, 6, np.column_stack([np.arange(50), np.arange(50) + 9])).decode().splitlines()
    for i, row in enumerate(v):
        ref = [str(i), str(i + 9)] + ["" if np.isnan(x) else ("%.6f" % x).replace("-0.000000", "0.000000") for x in row]
        assert lines[i] == ",".join(ref)


def test_written_tables_read_back(setup, tmp_path):
    sp, _, _, cams, prop = setup
    names = [c.name for c in cams]
    write_annotation(tmp_path, "Seq", names, prop)
    paths = annotation_paths(tmp_path, "Seq", "Cam2")
    t2 = read_table(paths["Keypoint2D"])
    assert t2.columns[0] == "5_0107_bp1_x" and len(t2.columns) == 3 * 17 * 2
    assert np.allclose(t2.values, prop.points2d[1].reshape(40, -1), atol=5e-7, equal_nan=True)
    t3 = read_table(paths["Keypoint3D"])
    assert np.allclose(t3.values, prop.points3d.reshape(40, -1), atol=5e-7, equal_nan=True)
    tb = read_table(paths["BBox"])
    assert tb.columns[:4] == ["5_0107_BBox_x", "5_0107_BBox_y", "5_0107_BBox_w", "5_0107_BBox_h"]
    assert np.allclose(tb.values, prop.bbox[1].reshape(40, -1), atol=5e-7, equal_nan=True)
    assert (paths["Keypoint2D"].read_text().splitlines()[0]).startswith(",frame,5_0107_bp1_x,5_0107_bp1_y")
    write_propagation_npz(tmp_path / "p.npz", prop, names)
    back, cam_names = read_propagation_npz(tmp_path / "p.npz")
    assert cam_names == names and back.birds == prop.birds
    assert np.array_equal(back.points2d, prop.points2d, equal_nan=True)


def test_world_points_vectorised_equals_loop(setup):
    sp, poses, bp, _, prop = setup
    X = world_points(poses.R[:3], poses.t[:3], bp, sp.point_body)
    for f in range(3):
        for b in range(3):
            for p in range(17):
                k = sp.point_body[p]
                exp = poses.R[f, b, k] @ bp[b, p] + poses.t[f, b, k]
                assert np.allclose(X[f, b, p], exp, equal_nan=True)


def test_csv_encoder_falls_back_for_huge_values():
    v = np.array([[1.5, 3e12, np.nan, -2.0]])
    assert encode_rows(v, 6, np.array([[0, 7]])).decode() == "0,7,1.500000,3000000000000.000000,,-2.000000\n"


def test_cameras_on_two_threads_equal_one_pass(setup):
    """Blocks of 8 frames: the cameras are projected on two threads (F > chunk); one block of
    all 40 frames: in a loop. Same 2D, visibility and forward-filled boxes."""
    sp, poses, bp, cams, prop = setup
    threaded = propagate(poses, bp, sp, cams, chunk=8)
    assert len(cams) > 1 and prop.points3d.shape[0] > 8
    for name in ("points2d", "visible", "bbox"):
        assert np.array_equal(getattr(threaded, name), getattr(prop, name), equal_nan=True), name
    assert prop.visible.any() and not prop.visible.all()  # bird 3 walks out of Cam1's view
