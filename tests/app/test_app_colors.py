"""Colour differences (CIEDE2000 against Sharma, Wu and Dalal 2005) and the keypoint palette rule."""

import numpy as np
import pytest

from app.colors import IDENTITY, MIN_DELTA_E, keypoint_colors
from pop3d.color_difference import delta_e2000_lab as delta_e2000
from pop3d.color_difference import srgb_to_lab

# Sharma, Wu and Dalal (2005), "The CIEDE2000 color-difference formula: implementation notes,
# supplementary test data, and mathematical observations", Table 1: L1 a1 b1 L2 a2 b2 dE00.
SHARMA = np.array([
    [50.0000, 2.6772, -79.7751, 50.0000, 0.0000, -82.7485, 2.0425],
    [50.0000, 3.1571, -77.2803, 50.0000, 0.0000, -82.7485, 2.8615],
    [50.0000, 2.8361, -74.0200, 50.0000, 0.0000, -82.7485, 3.4412],
    [50.0000, -1.3802, -84.2814, 50.0000, 0.0000, -82.7485, 1.0000],
    [50.0000, -1.1848, -84.8006, 50.0000, 0.0000, -82.7485, 1.0000],
    [50.0000, -0.9009, -85.5211, 50.0000, 0.0000, -82.7485, 1.0000],
    [50.0000, 0.0000, 0.0000, 50.0000, -1.0000, 2.0000, 2.3669],
    [50.0000, -1.0000, 2.0000, 50.0000, 0.0000, 0.0000, 2.3669],
    [50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0009, 7.1792],
    [50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0010, 7.1792],
    [50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0011, 7.2195],
    [50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0012, 7.2195],
    [50.0000, -0.0010, 2.4900, 50.0000, 0.0009, -2.4900, 4.8045],
    [50.0000, -0.0010, 2.4900, 50.0000, 0.0010, -2.4900, 4.8045],
    [50.0000, -0.0010, 2.4900, 50.0000, 0.0011, -2.4900, 4.7461],
    [50.0000, 2.5000, 0.0000, 50.0000, 0.0000, -2.5000, 4.3065],
    [50.0000, 2.5000, 0.0000, 73.0000, 25.0000, -18.0000, 27.1492],
    [50.0000, 2.5000, 0.0000, 61.0000, -5.0000, 29.0000, 22.8977],
    [50.0000, 2.5000, 0.0000, 56.0000, -27.0000, -3.0000, 31.9030],
    [50.0000, 2.5000, 0.0000, 58.0000, 24.0000, 15.0000, 19.4535],
    [50.0000, 2.5000, 0.0000, 50.0000, 3.1736, 0.5854, 1.0000],
    [50.0000, 2.5000, 0.0000, 50.0000, 3.2972, 0.0000, 1.0000],
    [50.0000, 2.5000, 0.0000, 50.0000, 1.8634, 0.5757, 1.0000],
    [50.0000, 2.5000, 0.0000, 50.0000, 3.2592, 0.3350, 1.0000],
    [60.2574, -34.0099, 36.2677, 60.4626, -34.1751, 39.4387, 1.2644],
    [63.0109, -31.0961, -5.8663, 62.8187, -29.7946, -4.0864, 1.2630],
    [61.2901, 3.7196, -5.3901, 61.4292, 2.2480, -4.9620, 1.8731],
    [35.0831, -44.1164, 3.7933, 35.0232, -40.0716, 1.5901, 1.8645],
    [22.7233, 20.0904, -46.6940, 23.0331, 14.9730, -42.5619, 2.0373],
    [36.4612, 47.8580, 18.3852, 36.2715, 50.5065, 21.2231, 1.4146],
    [90.8027, -2.0831, 1.4410, 91.1528, -1.6435, 0.0447, 1.4441],
    [90.9257, -0.5406, -0.9208, 88.6381, -0.8985, -0.7239, 1.5381],
    [6.7747, -0.2908, -2.4247, 5.8714, -0.0985, -2.2286, 0.6377],
    [2.0776, 0.0795, -1.1350, 0.9033, -0.0636, -0.5514, 0.9082],
])


def test_delta_e2000_matches_sharma_table():
    got = delta_e2000(SHARMA[:, 0:3], SHARMA[:, 3:6])
    assert np.allclose(got, SHARMA[:, 6], atol=1e-4), np.c_[got, SHARMA[:, 6]]
    assert np.allclose(delta_e2000(SHARMA[:, 3:6], SHARMA[:, 0:3]), got, atol=1e-9)  # symmetric


def test_srgb_to_lab_reference_colours():
    assert np.allclose(srgb_to_lab((255, 255, 255)), (100.0, 0.0, 0.0), atol=0.01)
    assert np.allclose(srgb_to_lab((0, 0, 0)), (0.0, 0.0, 0.0), atol=1e-9)
    assert np.allclose(srgb_to_lab((255, 0, 0)), (53.24, 80.09, 67.20), atol=0.05)


@pytest.mark.parametrize("plan", ["pigeon", "songbird", "one-body"])
def test_keypoint_colours_keep_away_from_every_identity_colour(plan):
    from pop3d._paths import resource_path
    from pop3d.species import read_species

    sp = read_species(resource_path("species", f"{plan}.toml"))
    drawn = keypoint_colors([k.rgb for k in sp.keypoints])
    assert len(drawn) == len(sp.keypoints)
    d = delta_e2000(srgb_to_lab(np.array(drawn, float))[:, None], srgb_to_lab(np.array(IDENTITY, float))[None])
    assert d.min() >= MIN_DELTA_E
    for rgb, k in zip(drawn, sp.keypoints):  # a plan colour that is already far enough is kept
        far = delta_e2000(srgb_to_lab(k.rgb)[None], srgb_to_lab(np.array(IDENTITY, float))).min() >= MIN_DELTA_E
        if far:
            assert rgb == k.rgb


def test_clashing_colours_move_the_least_and_stay_apart():
    clash = [IDENTITY[3]] * 4  # four keypoints in the red identity colour
    drawn = keypoint_colors(clash)
    lab = srgb_to_lab(np.array(drawn, float))
    assert delta_e2000(lab[:, None], srgb_to_lab(np.array(IDENTITY, float))[None]).min() >= MIN_DELTA_E
    pair = delta_e2000(lab[:, None], lab[None])[np.triu_indices(4, 1)]
    assert pair.min() >= 10.0  # not four copies of one replacement
    assert delta_e2000(lab[0], srgb_to_lab(IDENTITY[3])) < 40.0  # still reddish, not an arbitrary colour
