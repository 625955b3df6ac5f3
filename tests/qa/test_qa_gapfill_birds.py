"""The gap-fill evaluation fills one bird at a time (memory): its figures are exactly those of
filling every bird's series together in one (F, B, P, 3) array (each fill works per point series)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from pop3d.io.dataset import read_sequence
from pop3d.qa.gapfill_eval import (METHODS, detection_views, evaluate_gapfill, paper_gaps, removed_pairs,
                                   triangulate_predictions, triangulate_views)
from pop3d.qa.gaps import fill_gaps
from pop3d.qa.predictions import load_predictions


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    import pop3d

    out = tmp_path_factory.mktemp("gapfill-birds")
    path = pop3d.synthesize(out, birds=3, seconds=8, seed=2, video=False, progress=False)
    seq = read_sequence(path)
    pred = load_predictions(path / "Predictions", seq.camera_names, seq.birds, seq.species.keypoint_names,
                            seq.n_frames)
    return seq, pred


def _all_birds_at_once(seq, pred, seed, window=5, smooth=3, threshold=0.8):
    """The evaluation as one array: every bird's series filled together, per method."""
    pts = seq.points3d
    F, B = pts.shape[:2]
    rng = np.random.default_rng(seed)
    removed = np.stack([paper_gaps(F, rng) for _ in range(B)], axis=1)
    gapped = np.where(removed[:, :, None, None], np.nan, pts)
    kp = seq.species.keypoint_point_index
    truth = pts[:, :, kp]
    sel = removed[:, :, None] & np.isfinite(truth).all(-1)
    rmse = np.full((kp.size, len(METHODS)), np.nan)
    for j, m in enumerate(METHODS):
        tri = None
        if m == "hybrid":
            tri = np.full_like(pts, np.nan)
            near = binary_dilation(removed, np.ones((2 * window + 1, 1), bool))
            tri[:, :, kp] = triangulate_predictions(pred.points_px, pred.likelihood, seq.cameras, near, threshold)
        err = np.linalg.norm(fill_gaps(gapped, m, triangulated=tri, smooth_frames=smooth, window=window,
                                       species=seq.species).points[:, :, kp] - truth, axis=-1)
        for k in range(kp.size):
            e = err[..., k][sel[..., k]]
            have = np.isfinite(e)
            rmse[k, j] = np.sqrt(np.mean(e[have] ** 2)) if have.any() else np.nan
    return rmse, sel.reshape(-1, kp.size).sum(0)


def test_one_bird_at_a_time_gives_the_whole_array_figures(session):
    seq, pred = session
    res = evaluate_gapfill(seq.points3d, seq.species, pred, seq.cameras, seed=3)
    rmse, n = _all_birds_at_once(seq, pred, seed=3)
    assert np.isfinite(rmse).all() and (n > 0).all()
    np.testing.assert_array_equal(res.rmse, rmse)          # bit for bit, every method and keypoint
    np.testing.assert_array_equal(res.n, n)
    assert (res.coverage > 0).all()



def test_detections_triangulated_beforehand_give_the_same_figures(session):
    """``pop3d batch`` triangulates the detector views first and drops the predictions."""
    seq, pred = session
    removed = removed_pairs(seq.n_frames, len(seq.birds), seed=3)
    det = triangulate_views(detection_views(pred, removed), seq.cameras)
    assert np.isfinite(det).any() and np.isnan(det[~binary_dilation(removed, np.ones((11, 1), bool))]).all()
    a = evaluate_gapfill(seq.points3d, seq.species, pred, seq.cameras, seed=3)
    b = evaluate_gapfill(seq.points3d, seq.species, None, seq.cameras, seed=3, detections=det)
    np.testing.assert_array_equal(a.rmse, b.rmse)
    np.testing.assert_array_equal(a.coverage, b.coverage)
