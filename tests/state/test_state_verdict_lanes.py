"""Session lanes: the verdict lane tells accept, reject and fix apart; gaps are kept across lane-only changes."""

import numpy as np

from pop3d.state.session import VERDICT_CODES


def test_verdict_lane_codes_follow_the_verdict_kinds(fake_session):
    s = fake_session
    kinds = np.zeros((s.n_frames, len(s.birds)), np.uint8)
    kinds[5, 0], kinds[6, 0], kinds[30, 1] = VERDICT_CODES["accept"], VERDICT_CODES["reject"], VERDICT_CODES["fix"]
    events = []
    s.data_changed.connect(lambda: events.append(1))
    s.set_lanes(verdict_kinds=kinds)
    assert events and s.verdicts[5, 0] and s.verdicts[30, 1] and s.verdicts.sum() == 3
    lanes = s.lanes()
    row0, row1 = lanes.names.index(f"{s.birds[0]} verdicts"), lanes.names.index(f"{s.birds[1]} verdicts")
    assert lanes.codes[row0, 5] == 1 and lanes.codes[row0, 6] == 2 and lanes.codes[row1, 30] == 3
    assert lanes.masks[row0].sum() == 2 and lanes.codes[lanes.names.index(f"{s.birds[0]} flags")].sum() == 0
    s.set_lanes(verdicts=np.zeros_like(s.verdicts))  # a bool mask alone clears the kinds too
    assert not s.verdict_kinds.any()


def test_gaps_kept_across_lane_changes_recomputed_after_points_change(fake_session):
    s = fake_session
    before = s.gaps()
    s.points3d[40, 0] = np.nan  # changed in place: not seen until data_changed says so
    s.set_lanes(annotated=np.ones_like(s.annotated))
    assert np.array_equal(s.gaps(), before)  # a lane change keeps what is derived from the points
    s.notify_points_changed()
    assert s.gaps()[40, 0].all() and not before[40, 0].all()
    g = s.gaps()
    g[:] = False  # a copy: the cache is not changed through it
    assert s.gaps()[40, 0].all()
