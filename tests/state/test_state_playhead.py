"""Playhead: one current frame, clamped, signal only on real change."""

import numpy as np
import pytest

from pop3d.state.playhead import Playhead


def _recorder(ph):
    seen = []
    ph.frame_changed.connect(seen.append)
    return seen


def test_set_emits_once_per_real_change():
    ph = Playhead(100)
    seen = _recorder(ph)
    ph.frame = 5
    ph.frame = 5
    ph.frame = 5.2  # rounds to 5: no change
    ph.frame = 7
    assert seen == [5, 7]
    assert ph.frame == 7


def test_clamping_and_rounding():
    ph = Playhead(10)
    seen = _recorder(ph)
    ph.frame = 99
    assert ph.frame == 9
    ph.frame = -3
    assert ph.frame == 0
    ph.frame = 3.6
    assert ph.frame == 4
    assert seen == [9, 0, 4]
    with pytest.raises(ValueError):
        ph.frame = float("nan")


def test_step_and_loop():
    ph = Playhead(50, frame=45)
    assert ph.step(10) == 49
    ph.loop_range = (40, 44)
    ph.frame = 44
    assert ph.step(1, loop=True) == 40
    assert ph.step(-1, loop=True) == 44
    assert ph.step(-10, loop=True) == 44  # wraps inside the 5-frame range
    loops = []
    ph.loop_changed.connect(lambda a, b: loops.append((a, b)))
    ph.loop_range = (30, 20)  # sorted
    ph.loop_range = (20, 30)  # no change
    assert loops == [(20, 30)]


def test_echo_from_view_does_not_loop():
    """A view that writes the value back on every change must not recurse."""
    ph = Playhead(100)
    calls = []

    def view(frame):
        calls.append(frame)
        ph.frame = frame  # echo

    ph.frame_changed.connect(view)
    ph.frame = 12
    assert calls == [12]


def test_next_and_previous_in():
    ph = Playhead(100, frame=20)
    flagged = np.array([3, 20, 21, 80])
    assert ph.next_in(flagged, +1) == 21
    assert ph.next_in(flagged, -1) == 3
    ph.frame = 80
    assert ph.next_in(flagged, +1) is None
    ph.frame = 2
    assert ph.next_in(flagged, -1) is None


def test_rejects_empty():
    with pytest.raises(ValueError):
        Playhead(0)
