"""Published bounding-box rule (with its quirks) and the sync map."""

import numpy as np
import pytest

from pop3d.bbox import published_bbox
from pop3d.sync import SyncMap


def test_published_rule_margins_clamp_and_forward_fill():
    mask = np.array([True, True, False])
    p = np.array([
        [[[100.0, 50.0], [120.0, 60.0], [3830.0, 2150.0]]],   # frame 0
        [[[np.nan, np.nan], [130.0, 70.0], [200.0, 90.0]]],   # frame 1: a marker missing
        [[[10.0, 20.0], [30.0, 30.0], [40.0, 35.0]]],          # frame 2: near the corner
    ])
    box = published_bbox(p, mask)
    x, y = 100 - 60, 50 - 40
    assert box[0, 0] == pytest.approx([x, y, 3830 + 60 - x, 2150 + 60 - y])  # not clamped right
    assert np.array_equal(box[1], box[0])  # forward-filled
    assert box[2, 0, :2] == pytest.approx([0.0, 0.0])  # top-left clamped at 0
    assert box[2, 0, 2] == pytest.approx(40 + 60)


def test_boxes_are_nan_until_first_valid_frame():
    p = np.full((3, 1, 2, 2), np.nan)
    p[2, 0] = [[5, 5], [6, 6]]
    box = published_bbox(p, np.array([True, True]))
    assert np.isnan(box[:2]).all() and np.isfinite(box[2]).all()


def test_sync_map_interpolates_and_is_explicit_outside():
    s = SyncMap(np.array([10, 160, 310]), np.array([1001, 1501, 2001]))
    f = s.video_to_mocap([10, 85, 160, 310, 5, 400])
    assert f[:4] == pytest.approx([1001, 1251, 1501, 2001])
    assert np.isnan(f[4:]).all()
    lin = s.video_to_mocap([0, 320], outside="linear")
    assert lin == pytest.approx([1001 - 10 * 500 / 150, 2001 + 10 * 500 / 150])
    assert np.isnan(s.video_to_mocap([0], outside="linear", limit=5)[0])
    assert s.mocap_to_video([1251])[0] == pytest.approx(85)
    with pytest.raises(ValueError, match="strictly increasing"):
        SyncMap(np.array([0, 0]), np.array([1, 2]))
