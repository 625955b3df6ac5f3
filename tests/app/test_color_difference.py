"""CIEDE2000 against Sharma, Wu and Dalal's test data, and the app's colour rules stated with it."""

import itertools

import numpy as np
import pytest

from pop3d.color_difference import delta_e2000, delta_e2000_lab

# (L*a*b* 1, L*a*b* 2, ΔE00) pairs 1, 7, 14, 17, 25, 34 of Sharma et al. (2005), Table 1
SHARMA = [((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
          ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
          ((50.0, 2.49, -0.001), (50.0, -2.49, 0.0009), 7.1792),
          ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
          ((60.2574, -34.0099, 36.2677), (60.4626, -34.1751, 39.4387), 1.2644),
          ((2.0776, 0.0795, -1.135), (0.9033, -0.0636, -0.5514), 0.9082)]


@pytest.mark.parametrize("lab1,lab2,expected", SHARMA)
def test_matches_the_published_test_pairs(lab1, lab2, expected):
    assert delta_e2000_lab(lab1, lab2) == pytest.approx(expected, abs=1e-4)
    assert delta_e2000_lab(lab2, lab1) == pytest.approx(expected, abs=1e-4)


def test_srgb_extremes():
    assert delta_e2000((255, 255, 255), (0, 0, 0)) == pytest.approx(100.0, abs=1e-3)
    assert delta_e2000((10, 20, 30), (10, 20, 30)) == 0.0
    assert np.shape(delta_e2000([(0, 0, 0), (255, 0, 0)], (0, 0, 255))) == (2,)


def test_verdict_colours_differ_from_each_other_and_from_the_playhead():
    """The rule (app.timeline_view): accept, reject, fix and the playhead pairwise ΔE00 >= 20."""
    from app.timeline_view import PLAYHEAD_COLOR, VERDICT_COLORS

    colours = list(VERDICT_COLORS.values()) + [PLAYHEAD_COLOR]
    for a, b in itertools.combinations(colours, 2):
        assert delta_e2000(a, b) >= 20, (a, b, float(delta_e2000(a, b)))
