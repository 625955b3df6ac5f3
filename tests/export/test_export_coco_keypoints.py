"""COCO keypoint triplets built for all instances at once equal the one-by-one rule."""

from __future__ import annotations

import numpy as np

from pop3d.export.coco import _keypoint_lists
from pop3d.export.records import Instance


def _one(inst) -> list:
    kp = np.where(inst.visibility[:, None] > 0, inst.keypoints, 0.0)
    trip = np.concatenate([np.round(kp, 4), inst.visibility[:, None]], axis=1)
    return [float(v) if i % 3 < 2 else int(v) for i, v in enumerate(trip.ravel())]


def _instances(rng, n, k):
    return [Instance(f"b{i}", i, rng.uniform(-5, 4000, (k, 2)), rng.integers(0, 3, k),
                     np.array([1.0, 2.0, 3.0, 4.0])) for i in range(n)]


def test_batched_triplets_equal_the_per_instance_rule():
    rng = np.random.default_rng(3)
    insts = _instances(rng, 50, 9)
    insts[0].keypoints[0] = [-0.00001, 1.23456789]  # rounds to -0.0
    lists, counts = _keypoint_lists(insts)
    assert lists == [_one(i) for i in insts]
    assert [type(v) for v in lists[0][:3]] == [float, float, int]
    assert counts == [int((i.visibility > 0).sum()) for i in insts]


def test_mixed_body_plans_fall_back_to_one_by_one():
    rng = np.random.default_rng(4)
    insts = _instances(rng, 3, 9) + _instances(rng, 2, 5)
    lists, _ = _keypoint_lists(insts)
    assert lists == [_one(i) for i in insts] and len(lists[-1]) == 15
