"""The faster QA paths give numpy's own results bit for bit.

The short-last-axis helpers (:mod:`pop3d.qa.lastaxis`) against ``np.linalg.norm`` and
``np.isfinite(...).all(-1)``; the detector-3D test on two threads against one, block by
block; the per-body counts against the one-hot ``einsum`` they replace; the
explained-by-detector test on flat indices against the 4-index loop it replaces.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_qa_detector3d import CAMS, SP, _run, _scene

from pop3d.qa import detector3d
from pop3d.qa.detector3d import explained_by_detector, keypoint_partner
from pop3d.qa.flags import _per_body
from pop3d.qa.lastaxis import all_finite, distance


def _messy(shape, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(0, 1e3, shape) * 10.0 ** rng.integers(-6, 4, shape)
    a[rng.random(shape) < 0.1] = np.nan
    a[rng.random(shape) < 0.01] = np.inf
    return a


@pytest.mark.parametrize("dim", [2, 3])
def test_distance_is_numpys_norm_bit_for_bit(dim):
    a, b = _messy((5, 301, 7, dim), 1), _messy((5, 301, 7, dim), 2)
    with np.errstate(invalid="ignore"):                                  # inf - inf
        want, got = np.linalg.norm(a - b, axis=-1), distance(a, b)
        assert got.shape == want.shape
        assert np.array_equal(got, want, equal_nan=True)
        assert np.array_equal(distance(a, b[0]), np.linalg.norm(a - b[0], axis=-1), equal_nan=True)


def test_all_finite_is_isfinite_all():
    a = _messy((4, 999, 3), 3)
    assert np.array_equal(all_finite(a), np.isfinite(a).all(-1))
    assert np.array_equal(all_finite(a[..., :2]), np.isfinite(a[..., :2]).all(-1))


def test_per_body_counts_are_the_einsum_counts():
    rng = np.random.default_rng(4)
    mask = rng.random((3, 50, 4, len(SP.keypoint_names))) < 0.3
    kb = np.asarray(SP.keypoint_body)
    onehot = (kb[:, None] == np.arange(2)[None]).astype(np.int64)
    want = np.einsum("cfbk,kn->cfbn", mask.astype(np.int64), onehot)
    assert np.array_equal(_per_body(mask, kb, 2), want)


def _explained_by_index(pred_px, ann_px, sigma_px, partner, z_in):
    """The 4-index version :func:`explained_by_detector` had before flat indices."""
    miss_px = np.linalg.norm(pred_px - ann_px, axis=-1)
    with np.errstate(invalid="ignore"):
        miss = miss_px / sigma_px > z_in
        c, f, b, k = np.nonzero(miss)
        p, sig = pred_px[c, f, b, k], sigma_px[c, f, b, k]
        hit = (partner[k] != k) & (np.linalg.norm(p - ann_px[c, f, b, partner[k]], axis=-1) / sig <= z_in)
        for shift in range(1, pred_px.shape[2]):
            o = (b - shift) % pred_px.shape[2]
            scale = np.fmax(sig, sigma_px[c, f, o, k])
            hit |= np.linalg.norm(p - ann_px[c, f, o, k], axis=-1) / scale <= z_in
    out = np.zeros(miss.shape, bool)
    out[c[hit], f[hit], b[hit], k[hit]] = True
    return out


def test_explained_by_detector_on_flat_indices_is_the_indexed_test():
    truth, ann, px, pred, lik = _scene(seed=5, gross=0.2)
    partner = keypoint_partner(SP)
    pred[:, 40:60, 1] = px[:, 40:60, 0]                                  # bird 1 taken for bird 0
    pred[:, 70:80, 0] = px[:, 70:80, 0][:, :, partner]                   # a mirrored bird
    ann_px = np.stack([cam.project(ann) for cam in CAMS])
    sigma = np.full(lik.shape, 2.0)
    want = _explained_by_index(pred, ann_px, sigma, partner, 3.5)
    got = explained_by_detector(pred, ann_px, sigma, partner, 3.5)
    assert want.sum() > 100
    assert np.array_equal(got, want)


def test_detector_3d_on_two_threads_is_one_block_after_the_other(monkeypatch):
    truth, ann, px, pred, lik = _scene(seed=6, gross=0.1)
    ann[20:40, 0, np.asarray(SP.keypoint_body) == 1] += [25.0, 0, 0]
    monkeypatch.setattr(detector3d, "CHUNK_FRAMES", 37)                 # 9 blocks, the last short
    monkeypatch.setattr(detector3d, "BLOCK_THREADS", 1)
    one = _run(ann, pred, lik)
    monkeypatch.setattr(detector3d, "BLOCK_THREADS", 2)
    two = _run(ann, pred, lik)
    assert one.mask.any()
    for name in ("mask", "score", "distance", "explained", "noise", "elsewhere"):
        assert np.array_equal(getattr(one, name), getattr(two, name), equal_nan=True), name


def test_detector_errors_of_the_keypoints_among_all_points_are_those_of_a_keypoint_copy():
    from pop3d.qa.flags import detector_errors

    rng = np.random.default_rng(7)
    kp = np.asarray(SP.keypoint_point_index)
    points = _messy((3, 40, 2, SP.n_points, 2), 8)
    pred = points[:, :, :, kp] + rng.normal(0, 4, (3, 40, 2, kp.size, 2))
    size, lik = rng.uniform(20, 90, (3, 40, 2)), rng.random((3, 40, 2, kp.size))
    with np.errstate(invalid="ignore"):
        want = detector_errors(pred, lik, points[:, :, :, kp], size, 0.5)
        got = detector_errors(pred, lik, points, size, 0.5, keypoint_index=kp)
    assert np.array_equal(want[0], got[0], equal_nan=True) and np.array_equal(want[1], got[1])


def test_a_blanked_encoding_is_the_encoding_of_the_blanked_table():
    from pop3d.io.csvtable import encode_blocks

    rng = np.random.default_rng(9)
    values = np.round(rng.normal(0, 500, (1500, 3, 5, 2)), 3)
    blank = rng.random((1500, 3, 5, 1)) < 0.2
    frames = np.arange(1500) + 7
    want = b"".join(encode_blocks(frames, np.where(blank, np.nan, values).reshape(1500, -1)))
    got = b"".join(encode_blocks(frames, values, blank=blank))
    assert b",," in got and got == want


def test_the_noise_model_is_noise_scale_of_the_usable_predictions(monkeypatch):
    from pop3d.qa.detector3d import noise_scale
    from pop3d.qa.flags import FlagConfig, bird_size_px

    truth, ann, px, pred, lik = _scene(seed=10, gross=0.1)
    rng = np.random.default_rng(11)
    lik = rng.random(lik.shape)                                          # some below the threshold
    pred[rng.random(pred.shape[:-1]) < 0.1] = np.nan
    pts = np.full(ann.shape[:2] + (SP.n_points, 3), np.nan)
    pts[:, :, SP.keypoint_point_index] = ann
    size = bird_size_px(pts, CAMS, SP.keypoint_point_index)
    ann_px = np.stack([cam.project(ann) for cam in CAMS])
    usable = (np.isfinite(pred).all(-1) & np.isfinite(ann_px).all(-1) & (lik >= 0.5)
              & np.isfinite(size)[..., None])
    want = noise_scale(pred, ann_px, size, usable)
    monkeypatch.setattr(detector3d, "CHUNK_FRAMES", 41)
    got = detector3d.annotation_test(pred, lik, CAMS, ann, size, SP, np.ones(ann.shape[:2] + (2,), bool),
                                     FlagConfig()).noise
    assert np.isfinite(want).all() and np.array_equal(got, want)


def test_detector_errors_on_threads_are_numpys_norm_over_the_bird_size():
    from pop3d.qa.flags import detector_errors

    rng = np.random.default_rng(12)
    pred, prop = _messy((5, 60, 3, 4, 2), 13), _messy((5, 60, 3, 4, 2), 14)
    size, lik = rng.uniform(20, 90, (5, 60, 3)), rng.random((5, 60, 3, 4))
    with np.errstate(invalid="ignore", over="ignore"):
        want = np.linalg.norm(pred - prop, axis=-1) / size[..., None]
        unsure = np.isfinite(want) & (lik < 0.5)
        got, got_unsure = detector_errors(pred, lik, prop, size, 0.5)
    assert unsure.any() and np.array_equal(got_unsure, unsure)
    assert np.array_equal(got, np.where(unsure, np.nan, want), equal_nan=True)


def test_the_papers_flags_in_blocks_of_frames_are_those_of_one_block(monkeypatch):
    from pop3d.qa import flags
    from pop3d.qa.flags import FlagConfig, detector_flags

    rng = np.random.default_rng(15)
    K, kb = len(SP.keypoint_names), np.asarray(SP.keypoint_body)
    err = rng.gamma(2.0, 0.05, (4, 100, 3, K))
    err[rng.random(err.shape) < 0.2] = np.nan
    outlier = np.isfinite(err) & (rng.random(err.shape) < 0.3)
    err[1:, 10:30] = np.nan                                               # three cameras unsure here
    unsure = ~np.isfinite(err) & (rng.random(err.shape) < 0.5)
    unsure[1:, 10:30] = True
    posed = rng.random((100, 3, 2)) < 0.9
    one = detector_flags(err, unsure, outlier, kb, 2, posed, FlagConfig())
    monkeypatch.setattr(flags, "COMBINE_FRAMES", 7)                      # 15 blocks, the last short
    blocks = detector_flags(err, unsure, outlier, kb, 2, posed, FlagConfig())
    assert one["detector"][0].any() and one["low_likelihood"][0].any()
    for reason in one:
        for a, b in zip(one[reason], blocks[reason]):
            assert a.dtype == b.dtype and np.array_equal(a, b), reason


def _rigidity_by_numpy(errors, block):
    """The report's arrays as ``np.nanmedian`` and ``np.nanpercentile`` give them."""
    import warnings

    from pop3d.qa.flags import _nanmedian_small

    K = errors.shape[-1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        per_frame = _nanmedian_small(errors, axis=0)
        med = np.stack([np.nanmedian(per_frame[s:s + block], axis=0) for s in range(0, errors.shape[1], block)])
        overall = np.nanmedian(per_frame.reshape(-1, K), axis=0)
        q75, q25 = np.nanpercentile(med.reshape(-1, K), [75, 25], axis=0)
    return med, overall, q75 - q25


@pytest.mark.parametrize("frames, birds", [(2000, 3), (901, 1), (40, 2)])
def test_the_rigidity_report_is_numpys_medians_and_warns_of_nothing(frames, birds, monkeypatch):
    import warnings

    from pop3d.qa import rigidity

    rng = np.random.default_rng(frames)
    e = rng.gamma(2, 0.05, (4, frames, birds, 6))
    e[rng.random(e.shape) < 0.3] = np.nan
    e[:, :, :, 4] = np.nan                                                # a keypoint never tested
    e[:, : frames // 2, 0, 3] = np.nan                                    # nor in the first blocks
    e[rng.random(e.shape) < 0.002] = np.inf
    monkeypatch.setattr(rigidity, "_MEDIAN_FRAMES", 333)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                                    # also numpy's RuntimeWarnings
        got = rigidity.rigidity_report(e, list("abcdef"), block_frames=300)
    for name, want in zip(("median", "overall", "variability"), _rigidity_by_numpy(e, 300)):
        assert getattr(got, name).shape == want.shape and getattr(got, name).tobytes() == want.tobytes(), name
    assert np.isnan(got.overall[4]) and np.isfinite(got.overall[:4]).all()


def test_predictions_mapped_together_are_each_camera_mapped_alone():
    from pathlib import Path

    from pop3d.qa.prediction_files import RawPredictions
    from pop3d.qa.predictions import map_predictions

    rng = np.random.default_rng(16)
    cams, birds, kps = ["Cam1", "Cam2", "Cam3"], ["b1", "b2"], ["beak", "nose", "eye"]
    xy = rng.uniform(0, 3000, (3, 50, 2, 3, 2))
    xy[rng.random(xy.shape) < 0.05] = np.nan                              # one coordinate: the point goes
    lik = rng.random((3, 50, 2, 3))
    raws = {cam: RawPredictions(np.arange(50) if c != 1 else np.arange(50)[::-1] + 3, ["b2", "b1"],
                                ["eye", "beak", "nose"], xy[c], lik[c], Path(f"{cam}.csv"), True)
            for c, cam in enumerate(cams) if c != 2}                      # reversed rows, no file for Cam3
    together = map_predictions(raws, cams, birds, kps, 60)
    assert "camera Cam3: no prediction file" in together.problems
    assert np.isnan(together.points_px[2]).all() and np.isnan(together.likelihood[2]).all()
    for c, cam in enumerate(cams[:2]):
        alone = map_predictions({cam: raws[cam]}, [cam], birds, kps, 60)
        assert np.array_equal(together.points_px[c], alone.points_px[0], equal_nan=True)
        assert np.array_equal(together.likelihood[c], alone.likelihood[0], equal_nan=True)
    assert np.isfinite(together.points_px[1, 3:53]).any() and np.isnan(together.points_px[1, :3]).all()
    half = np.isfinite(together.points_px).sum(-1) == 1
    assert not half.any() and np.isnan(together.likelihood[~np.isfinite(together.points_px[..., 0])]).all()
