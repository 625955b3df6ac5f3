"""FlagCursor: the current flag from the playhead and the selected bird; next, previous, next unreviewed."""

import numpy as np

from pop3d.state.flag_cursor import FlagCursor


def test_walks_flags_in_frame_order_selecting_each_bird(fake_session):
    s, cur = fake_session, FlagCursor(fake_session)  # flags at 5 (b0 hd), 6 (b0 hd), 30 (b1), 31 (b1), 45 (b0 all)
    s.playhead.frame = 0
    assert cur.current() is None
    seen = []
    while (row := cur.go(cur.step(1))) is not None:
        seen.append((s.playhead.frame, s.selected_bird, row))
    assert [f for f, _, _ in seen] == [5, 6, 30, 31, 45]
    assert [b for _, b, _ in seen] == [0, 0, 1, 1, 0]
    assert cur.current() == seen[-1][2] and cur.step(1) is None
    assert cur.go(cur.step(-1)) is not None and s.playhead.frame == 31


def test_from_a_frame_without_flag_and_with_several_flags_in_one_frame(fake_session):
    from pop3d.state.session import Flags

    s = fake_session
    s.set_flags(Flags(np.array([20, 20, 20, 8]), np.array([1, 0, 0, 1]), np.array([0, 1, 0, -1]),
                      np.array(["a", "b", "c", "d"], object), np.array([1.0, 2.0, np.nan, 4.0])))
    cur = FlagCursor(s)
    s.playhead.frame = 10
    assert cur.step(-1) == 3 and cur.step(1) in (1, 2)  # between 8 and 20
    order = []
    cur.go(cur.step(1))
    order.append(cur.current())
    while (r := cur.step(1)) is not None:
        order.append(cur.go(r))
    assert sorted(order) == [0, 1, 2] and len(set(order)) == 3  # each flag of frame 20 once
    s.select_bird(1)
    cur._last = None
    assert cur.current() == 0  # the selected bird's flag at this frame
    info = cur.describe(2)
    assert info.frame == 20 and info.bird == s.birds[0] and info.part == "bp" and np.isnan(info.score)
    assert info.keypoints == tuple(k.name for k in s.species.keypoints if k.body == "bp")
    assert info.count == 4 and info.views  # the fake birds are inside every camera


def test_next_unreviewed_skips_reviewed_rows(fake_session):
    s, cur = fake_session, FlagCursor(fake_session)
    s.playhead.frame = 0
    reviewed = {0, 1, 2}
    assert cur.go(cur.step(1, skip=lambda r: r in reviewed)) == 3 and s.playhead.frame == 31
    assert cur.step(1, skip=lambda r: True) is None
    assert cur.key(4) == (45, s.birds[0], "")


def test_views_carry_the_detector_distance_when_predictions_are_loaded(fake_session):
    s = fake_session
    kp = s.species.keypoint_point_index
    pred = np.repeat(s.points2d[:, :, :, kp][..., :2], 1, axis=0) + np.array([3.0, 4.0])  # 5 px off everywhere
    s.set_predictions(pred)
    info = FlagCursor(s).describe(0)
    assert info.views and all(v.endswith("(5.0 px)") for v in info.views), info.views
