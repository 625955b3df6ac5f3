"""ID label placement: no label covers another label or crosses a box line, on random scenes."""

import numpy as np
import pytest

from pop3d.labels_layout import crosses_outline, place_labels, rects_overlap


def _check(boxes, sizes, pos, gap):
    rects = np.concatenate([pos, sizes], 1)
    n = len(boxes)
    for i in range(n):
        if not np.isfinite(boxes[i]).all():
            assert np.isnan(pos[i]).all()
            continue
        assert np.isfinite(pos[i]).all()
        for j in range(n):
            if np.isfinite(boxes[j]).all():
                assert not crosses_outline(rects[i], boxes[j], gap), (i, j, rects[i], boxes[j])
            if j != i and np.isfinite(boxes[j]).all():
                assert not rects_overlap(rects[i], rects[j], gap), (i, j, rects[i], rects[j])


@pytest.mark.parametrize("seed", range(60))
def test_random_scenes_have_no_overlaps(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 13))
    crowd = float(rng.choice([150.0, 400.0, 1000.0]))  # from a tight flock to a sparse one
    xy = rng.uniform(0, crowd, (n, 2))
    wh = rng.uniform(15, 160, (n, 2))
    boxes = np.concatenate([xy, wh], 1)
    boxes[rng.random(n) < 0.1] = np.nan  # birds not seen in this view
    sizes = np.stack([rng.uniform(30, 90, n), rng.uniform(10, 18, n)], 1)
    gap = float(rng.choice([0.0, 2.0]))
    pos = place_labels(boxes, sizes, gap=gap, bounds=(0, 0, crowd + 100, crowd + 100))
    _check(boxes, sizes, pos, gap)


def test_a_lone_box_gets_its_label_above_left():
    (x, y), = place_labels([[100, 100, 50, 40]], [[30, 12]], gap=2)
    assert x == 100 and 100 - 12 - 3 <= y < 100 - 12 - 2


def test_bounds_are_preferred_and_the_top_edge_moves_the_label_below():
    (x, y), = place_labels([[100, 3, 50, 40]], [[30, 12]], gap=2, bounds=(0, 0, 500, 500))
    assert x == 100 and 3 + 40 + 2 < y <= 3 + 40 + 3


def test_touching_boxes_do_not_stack_labels_on_each_other():
    boxes = np.array([[100, 100, 60, 40], [100, 100, 60, 40], [130, 90, 60, 40]], float)  # a huddle
    sizes = np.full((3, 2), (40.0, 14.0))
    pos = place_labels(boxes, sizes, gap=2)
    _check(boxes, sizes, pos, 2)
    assert len({tuple(p) for p in pos}) == 3


def test_crossing_and_overlap_predicates():
    box = np.array([0, 0, 100, 100.0])
    assert crosses_outline([90, 40, 20, 10], box)  # straddles the right edge
    assert not crosses_outline([40, 40, 20, 10], box)  # strictly inside
    assert crosses_outline([-10, -10, 200, 200], box)  # covers the whole box
    assert not crosses_outline([120, 40, 20, 10], box)  # outside
    assert rects_overlap([0, 0, 10, 10], [9, 9, 5, 5]) and not rects_overlap([0, 0, 10, 10], [11, 0, 5, 5])


def test_a_label_is_not_put_on_another_bird_to_stay_on_screen():
    # a zoomed view (289 x 345 px): bird 1's box is off to the right, bird 0's box is in sight
    boxes = np.array([[86, 125, 117, 95], [412, 177, 127, 105], [290, 98, 116, 98]], float)
    sizes = np.array([[60, 15], [68, 15], [60, 15]], float)
    pos = place_labels(boxes, sizes, gap=2, bounds=(0, 0, 289, 345))
    rects = np.concatenate([pos, sizes], 1)
    assert not rects_overlap(rects[1], boxes[0]) and not rects_overlap(rects[1], boxes[2])
    assert rects_overlap(rects[1], boxes[1], margin=80)  # next to its own box
