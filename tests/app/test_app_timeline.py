"""TimelineView: lanes pooled to screen columns, cursor bound to the Playhead, seeking, zoom."""

import numpy as np
import pytest
from PySide6 import QtCore

from app.timeline_view import TimelineView
from pop3d.state.session import Lanes

pytestmark = pytest.mark.gui
Qt = QtCore.Qt


@pytest.fixture
def timeline(qtbot, fake_session):
    tl = TimelineView(fake_session)
    tl.resize(900, 260)
    qtbot.addWidget(tl)
    tl.show()
    qtbot.waitExposed(tl)
    tl.show_range(0, fake_session.n_frames - 1)
    return tl


def _brute_pool(masks, i0, i1, n_cols):
    edges = np.rint(np.linspace(i0, i1, n_cols + 1)).astype(int)
    return np.array([[m[a:b].any() for a, b in zip(edges[:-1], edges[1:])] for m in masks])


def test_pooling_matches_brute_force(qtbot):
    rng = np.random.default_rng(3)
    masks = rng.random((6, 5000)) < 0.01
    tl = TimelineView()
    qtbot.addWidget(tl)
    tl.resize(700, 200)
    tl.show()
    qtbot.waitExposed(tl)
    tl.set_lanes(Lanes(tuple(f"l{i}" for i in range(6)), np.arange(6) // 2, ("flags",) * 6, masks))
    for first, last in [(0, 4999), (1000, 1400), (17, 60)]:
        tl.show_range(first, last)
        img = tl._image.image
        x0, x1 = tl.visible_range()
        i0 = int(np.clip(np.floor(x0 + 0.5), 0, 4999))
        i1 = int(np.clip(np.ceil(x1 + 0.5), i0 + 1, 5000))
        want = _brute_pool(masks, i0, i1, img.shape[1])
        got = (img == tl._colors[:, None, :]).all(-1)
        assert (got == want).all()
        assert img.shape[1] <= max(1, int(tl.getViewBox().width()))


def test_single_flag_survives_zoom_out(qtbot):
    """One flagged frame among 36,000 still colours a screen column."""
    masks = np.zeros((1, 36000), bool)
    masks[0, 12345] = True
    tl = TimelineView()
    qtbot.addWidget(tl)
    tl.resize(600, 120)
    tl.show()
    qtbot.waitExposed(tl)
    tl.set_lanes(Lanes(("a",), np.zeros(1, int), ("flags",), masks))
    tl.show_range(0, 35999)
    hit = (tl._image.image == tl._colors[0]).all(-1)
    assert hit.sum() == 1


def test_cursor_follows_playhead(timeline, fake_session):
    fake_session.playhead.frame = 42
    assert timeline._cursor.value() == 42 and timeline.drawn_frame == 42


def test_click_seeks(timeline, fake_session, qtbot):
    vb = timeline.getViewBox()
    pos = timeline.mapFromScene(vb.mapViewToScene(QtCore.QPointF(17.2, 1.5)))
    qtbot.mouseClick(timeline.viewport(), Qt.MouseButton.LeftButton, pos=pos)
    assert fake_session.playhead.frame == 17


def test_zoom_to_range_and_keep_cursor_visible(timeline, fake_session):
    timeline.show_range(10, 20)
    x0, x1 = timeline.visible_range()
    assert x0 == pytest.approx(9.5, abs=0.6) and x1 == pytest.approx(20.5, abs=0.6)
    assert timeline._image.image.shape[1] == 11  # one column per frame when zoomed in
    fake_session.playhead.frame = 50
    x0, x1 = timeline.visible_range()
    assert x0 <= 50 <= x1


def test_expand_by_reason(timeline, fake_session):
    n = len(timeline.lanes.names)
    timeline.set_expanded(True)
    assert len(timeline.lanes.names) > n
    assert any(k == "flags:gesd" for k in timeline.lanes.kind)
    timeline.set_expanded(False)
    assert len(timeline.lanes.names) == n


def test_reload_on_new_flags(timeline, fake_session):
    from pop3d.state.session import Flags

    fake_session.set_flags(Flags(np.array([50]), np.array([1]), np.array([0]),
                                 np.array(["speed"], object), np.ones(1)))
    i = timeline.lanes.names.index("101_0107 flags")
    assert np.flatnonzero(timeline.lanes.masks[i]).tolist() == [50]
