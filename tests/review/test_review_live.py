"""Live triangulation of one frame's clicks, and frame suggestions (GUI-free)."""

import cv2
import numpy as np

from pop3d.export.demo import demo_points3d, demo_rig
from pop3d.annotation.store import AnnotationStore, SetPoint
from pop3d.pipeline.triangulate import Flag
from pop3d.annotation.live import live_triangulation
from pop3d.annotation.suggest import body_rotations, suggest_frames
from pop3d.species import default_species


def _cv_project(cam, X):
    px, _ = cv2.projectPoints(np.asarray(X, float).reshape(-1, 1, 3), cam.rvec, cam.tvec, cam.K, cam.dist)
    return px.reshape(-1, 2)


def _store(cams, sp):
    return AnnotationStore([c.name for c in cams], ["452_0107", "453_0107"], list(sp.keypoint_names))


def test_two_clicks_give_the_point_and_its_reprojection_everywhere():
    sp, cams = default_species(), demo_rig()
    X = np.array([120.0, -80.0, 260.0])
    st = _store(cams, sp)
    truth = np.array([_cv_project(c, X)[0] for c in cams])  # OpenCV, independent of Camera.project
    for c in (0, 2):
        SetPoint(st, c, 7, 1, "hd_beak", truth[c]).redo()
    live = live_triangulation(st, 7, cams)
    k = list(sp.keypoint_names).index("hd_beak")
    assert np.allclose(live.points[1, k], X, atol=1e-6)
    assert np.allclose(live.reprojected[:, 1, k], truth, atol=1e-6)
    assert np.isnan(live.residual[[1, 3], 1, k]).all() and (live.residual[[0, 2], 1, k] < 1e-6).all()
    assert np.isnan(live.points[0]).all() and np.isnan(live.points[1, k + 1]).all()
    assert "2 views" in live.describe(1, k)


def test_one_click_is_not_enough_and_a_wrong_click_is_rejected():
    sp, cams = default_species(), demo_rig()
    X = np.array([0.0, 50.0, 300.0])
    st = _store(cams, sp)
    SetPoint(st, 0, 2, 0, "bp_tail", _cv_project(cams[0], X)[0]).redo()
    live = live_triangulation(st, 2, cams)
    k = list(sp.keypoint_names).index("bp_tail")
    assert np.isnan(live.points[0, k]).all() and live.flags[0, k] & Flag.TOO_FEW_VIEWS
    assert "click a second view" in live.describe(0, k)
    rng = np.random.default_rng(1)
    for c in (1, 2, 3):
        SetPoint(st, c, 2, 0, "bp_tail", _cv_project(cams[c], X)[0] + rng.normal(0, 0.3, 2)).redo()
    SetPoint(st, 3, 2, 0, "bp_tail", _cv_project(cams[3], X)[0] + [40.0, -25.0]).redo()  # a slip
    live = live_triangulation(st, 2, cams)
    assert np.linalg.norm(live.points[0, k] - X) < 3.0
    assert not live.used[3, 0, k] and live.residual[3, 0, k] > 30
    assert live.flags[0, k] & Flag.VIEW_REJECTED and "disagrees" in live.describe(0, k)


def test_suggestions_are_diverse_and_well_seen():
    sp, cams = default_species(), demo_rig()
    p3 = demo_points3d(n_frames=120, n_birds=2, seed=3)
    sug = suggest_frames(p3, cams, sp, bird=0, n=6, annotated=[0], min_gap=5)
    assert len(sug.frames) == 6 and len(set(sug.frames.tolist())) == 6
    assert (np.abs(sug.frames[:, None] - np.r_[sug.frames, 0][None]) >= 5).sum() >= 6 * 6
    assert (sug.views >= 2).all()
    # the first pick is the orientation farthest from the annotated frame 0
    R = body_rotations(p3, sp, 0)
    ang = np.degrees(np.arccos(np.clip((np.einsum("fij,ij->f", R[:, 0], R[0, 0]) - 1) / 2, -1, 1)))
    assert sug.novelty_deg[0] > 0.8 * np.nanmax(ang[5:])
    # novelty decreases as the orientation space fills up
    assert sug.novelty_deg[-1] < sug.novelty_deg[0]


def test_frames_without_views_are_never_suggested():
    sp, cams = default_species(), demo_rig()
    p3 = demo_points3d(n_frames=60, n_birds=1, seed=2)
    p3[:30] += [1e5, 0, 0]  # far outside every camera for the first half
    sug = suggest_frames(p3, cams, sp, bird=0, n=5)
    assert (sug.frames >= 30).all()


def test_incremental_update_equals_a_full_solve():
    from pop3d.annotation.live import update_live

    sp, cams = default_species(), demo_rig()
    st = _store(cams, sp)
    rng = np.random.default_rng(5)
    p3 = demo_points3d(n_frames=1, n_birds=2, seed=1)[0]
    live = None
    for step in range(25):
        b, k, c = rng.integers(2), rng.integers(len(sp.keypoints)), rng.integers(4)
        X = p3[b, sp.keypoint_point_index[k]]
        value = None if step % 7 == 6 else tuple(_cv_project(cams[c], X)[0] + rng.normal(0, 0.5, 2))
        SetPoint(st, c, 4, b, k, value).redo()
        live = update_live(live, st, 4, cams)
        full = live_triangulation(st, 4, cams)
        for a, f in zip((live.points, live.reprojected, live.residual), (full.points, full.reprojected, full.residual)):
            # the refinement stops on a batch-wide step size: other points change the last iteration (< 1e-6)
            assert np.allclose(a, f, atol=1e-6, rtol=0, equal_nan=True)
        assert np.array_equal(live.used, full.used) and np.array_equal(live.flags, full.flags)
        assert np.array_equal(live.clicks, full.clicks, equal_nan=True)
