"""LED sync on the switch-on and switch-off of every flash, against the simulator's true clocks.

The clocks are those ``pop3d synth`` draws (:func:`pop3d.synth.timing.make_clocks`); the video's
LED brightness is the lit share of each frame's exposure (as the renderer draws it), the mo-cap's
sync object is the one the simulator writes (its LED markers seen in the rows sampled while lit).
"""

from dataclasses import replace

import numpy as np
import pytest

from pop3d.assemble.steps import Limits, MocapImport, StepReport, sync_on_signal
from pop3d.calib import ledsync
from pop3d.calib.flashedges import mocap_edges, video_edges
from pop3d.calib.syncfit import CLOCK_PRIOR_SD_PPM, drift_posterior, fit_edges, polygon_centroid
from pop3d.mocap import MocapData
from pop3d.synth.timing import make_clocks


def clocks_for(seed, seconds, **kw):
    return make_clocks(seconds, np.random.default_rng(seed), **kw)


def true_edges(c):
    """(K, 2) true switch-on / switch-off times of every flash in video frames and in mo-cap frame numbers."""
    f = np.asarray(c.flash_times)
    t = np.stack([f, f + c.flash_duration], axis=1)
    return (t - c.video_t0) * c.video_rate, c.mocap_first_frame + t * c.mocap_rate


def signal(c, seed=0, dark=120.0):
    rng = np.random.default_rng(seed)
    return np.clip(np.rint(dark + (255 - dark) * c.led_fraction() + rng.normal(0, 1.5, c.n_video)), 0, 255)


def mocap_import(c):
    pts = np.zeros((c.n_mocap, 6, 3)) + np.arange(6)[None, :, None]
    pts[~c.led_on(c.mocap_times()), 4:] = np.nan
    labels = [f"SyncBox:m{i}" for i in range(1, 5)] + ["SyncBox:led1", "SyncBox:led2"]
    return MocapImport(MocapData(labels, pts, c.mocap_frames(), c.mocap_rate), None, {}, list(range(6)), "SyncBox")


def map_error_ms(res, c):
    """(K,) error of the fitted map at every flash's first lit video frame, ms."""
    v = res.sync.video_frames.astype(float)
    true_m = c.mocap_first_frame + (c.video_t0 + v / c.video_rate) * c.mocap_rate
    return (res.a + res.b * v - true_m) / c.mocap_rate * 1e3


def true_drift_ppm(c):
    return (c.video_fps / c.video_rate - 1) * 1e6


def test_led_fraction_integrates_the_exposure():
    c = clocks_for(3, 30.0)
    frac = c.led_fraction()
    assert c.exposure == pytest.approx(1 / c.video_rate)
    partial = (frac > 0) & (frac < 1)
    assert partial.any() and partial.sum() <= 2 * len(c.flash_times)
    # a whole exposure window per frame: the lit shares add up to the flash's duration in frames
    lit = [frac[int(v0) - 2:int(v0) + 12].sum() for v0 in true_edges(c)[0][1:-1, 0]]
    assert np.allclose(lit, c.flash_duration * c.video_rate, atol=1e-6)
    instant = replace(c, exposure=0.0)
    assert np.array_equal(instant.led_fraction(), c.led_on(c.video_times()).astype(float))


@pytest.mark.parametrize("share", [1.0, 0.5])
def test_edge_intervals_hold_the_true_edges(share):
    c = clocks_for(11, 60.0, exposure_share=share)
    ve = video_edges(signal(c), exposure=share)
    tv, tm = true_edges(c)
    assert ve.leading is not None  # the video starts inside its first flash
    rows = ve.edges
    seen = tv[:len(rows)]
    on_ok = np.isnan(rows[:, 0]) | ((rows[:, 0] <= seen[:, 0]) & (seen[:, 0] <= rows[:, 1]))
    off_ok = np.isnan(rows[:, 2]) | ((rows[:, 2] <= seen[:, 1]) & (seen[:, 1] <= rows[:, 3]))
    assert on_ok.all() and off_ok.all()
    width = np.concatenate([rows[:, 1] - rows[:, 0], rows[:, 3] - rows[:, 2]])
    width = width[np.isfinite(width)]
    if share == 1.0:  # every edge falls in some frame's exposure: timed to a fraction of a frame
        assert width.max() < 0.13
    else:  # half of them fall in the dead time between exposures: only that gap
        assert 0.3 < np.mean(width > 0.2) < 0.7 and width.max() < 0.6
    me = mocap_edges(4 + 2 * c.led_on(c.mocap_times()), c.mocap_frames())
    k = np.searchsorted(tm[:, 0], me.edges[:, 1]) - 1  # the flash each run belongs to
    inside = (me.edges[:, [0, 2]] <= tm[k]) & (tm[k] <= me.edges[:, [1, 3]])
    assert (inside | np.isnan(me.edges[:, [0, 2]])).all()


def test_polygon_holds_the_true_line_and_its_drift_shrinks_with_length():
    half = {}
    for seconds in (60.0, 300.0):
        c = clocks_for(5, seconds)
        tv, tm = true_edges(c)
        ve = video_edges(signal(c))
        me = mocap_edges(4 + 2 * c.led_on(c.mocap_times()), c.mocap_frames())
        n = min(len(ve.edges), len(me.edges))
        rows = ledsync.edge_rows(ve.edges[:n], me.edges[:n])
        fit = fit_edges(rows, c.video_fps, c.mocap_rate, 200.0)
        assert fit.miss < 0.05 and not fit.bounded_by_clocks
        lo, hi = fit.drift_range_ppm
        assert lo - 1e-6 <= true_drift_ppm(c) <= hi + 1e-6 and lo <= fit.drift_ppm <= hi
        assert abs(fit.polygon_drift_ppm - true_drift_ppm(c)) <= 2 * fit.drift_halfwidth_ppm + 1e-6
        half[seconds] = fit.drift_halfwidth_ppm
    assert half[300.0] < 0.3 * half[60.0]
    square = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], float) + 1e4
    assert np.allclose(polygon_centroid(square), [1e4 + 1, 1e4 + 0.5])


def test_long_recording_every_flash_within_2ms_and_drift_identified():
    c = clocks_for(21, 300.0)
    res, rep = sync_on_signal(signal(c, 4), c.video_fps, "Cam1", mocap_import(c), Limits())
    assert isinstance(rep, StepReport)
    err = map_error_ms(res, c)
    assert err.size >= len(c.flash_times) - 1 and np.abs(err).max() < 2.0
    assert res.drift_identified and rep.figures["drift_identified"] and 3 * rep.figures["drift_sd_ppm"] <= 20.0
    assert abs(rep.figures["drift_ppm"] - true_drift_ppm(c)) < 20.0
    assert abs(rep.figures["drift_ppm"] - res.edge_fit.polygon_drift_ppm) < rep.figures["drift_sd_ppm"]  # data decide
    assert rep.figures["n_edges"] > 100 and rep.figures["flash_drift_halfwidth_ppm"] <= 20.0
    lo, hi = rep.figures["edge_window_ms"]
    assert lo <= 0 <= hi and hi - lo < 3.0


def test_short_recording_takes_the_clocks_prior_within_what_the_edges_allow():
    c = clocks_for(22, 10.0)
    res, rep = sync_on_signal(signal(c), c.video_fps, "Cam2", mocap_import(c), Limits())
    f = rep.figures
    assert not f["drift_identified"] and f["drift_sd_ppm"] == pytest.approx(CLOCK_PRIOR_SD_PPM, rel=0.1)
    assert abs(f["drift_ppm"]) < f["drift_sd_ppm"] and abs(f["drift_ppm"] - true_drift_ppm(c)) < 3 * f["drift_sd_ppm"]
    assert f["drift_bound_ppm"] == pytest.approx(3 * f["drift_sd_ppm"])
    assert res.drift_ppm == pytest.approx(f["drift_ppm"])  # the map uses the estimate
    assert any("drift not identified" in w for w in rep.warnings)
    # the offset stays inside what the edges allow: the true map lies in the reported window
    lo, hi = res.edge_window()
    v = res.sync.video_frames.astype(float)
    true_m = c.mocap_first_frame + (c.video_t0 + v / c.video_rate) * c.mocap_rate
    assert np.all(lo - 0.02 <= true_m - res.b * v) and np.all(true_m - res.b * v <= hi + 0.02)
    assert np.abs(map_error_ms(res, c)).max() < 2.0


def test_edges_on_one_side_of_zero_drift_keep_the_map_inside_them():
    """60 s whose edges allow only drifts of +51 to +200 ppm (the clocks' bound closes them on one side):
    the map's drift is the prior's most likely one within them, so the map passes through every edge (held
    at 0 before, it missed them and was 4.8 ms off)."""
    from pop3d.assemble.joint import edge_miss_ms

    c = replace(clocks_for(35, 60.0), drift_ppm=-160.0)  # the video clock 160 ppm slow: drift +160
    res, rep = sync_on_signal(signal(c), c.video_fps, "Cam2", mocap_import(c), Limits())
    lo, hi = res.edge_fit.drift_range_ppm
    assert res.edge_fit.bounded_by_clocks and lo > 0.0
    assert lo <= res.drift_ppm <= hi and lo <= true_drift_ppm(c) <= hi
    assert edge_miss_ms(res) == 0.0 and np.abs(map_error_ms(res, c)).max() < 3.0
    assert not rep.figures["drift_identified"]


def test_drift_posterior_weighs_the_prior_in_only_where_the_edges_leave_room():
    b0 = 100 / 29.97
    ab = lambda lo_ppm, hi_ppm: np.array([[0, b0 * (1 + lo_ppm * 1e-6)], [1, b0 * (1 + lo_ppm * 1e-6)],  # noqa: E731
                                          [1, b0 * (1 + hi_ppm * 1e-6)], [0, b0 * (1 + hi_ppm * 1e-6)]])
    a, _, d, sd = drift_posterior(ab(40, 44), b0)  # narrow: the edges decide
    assert d == pytest.approx(42, abs=0.05) and sd == pytest.approx(4 / np.sqrt(12), rel=0.02)
    assert a == pytest.approx(0.5)
    _, _, d, sd = drift_posterior(ab(-200, 200), b0)  # open: the prior, truncated far out
    assert abs(d) < 0.1 and sd == pytest.approx(CLOCK_PRIOR_SD_PPM, rel=0.01)
    _, _, d, sd = drift_posterior(ab(50, 200), b0)  # one-sided: inside, near its edge nearest 0
    assert 50 < d < 50 + 1.2 * sd and sd < 0.5 * CLOCK_PRIOR_SD_PPM


def test_stated_drift_sigma_covers_the_truth_over_seeds():
    """60 s of flashes (drift not identified): the errors of the map's drift over 24 recordings against its
    stated 1-sigma (the edges with the clocks' prior): neither much too small nor much too large."""
    z, err = [], []
    for seed in range(60, 84):
        c = clocks_for(seed, 60.0)
        res, _ = sync_on_signal(signal(c, seed), c.video_fps, "Cam1", mocap_import(c), Limits())
        err.append(res.drift_ppm - true_drift_ppm(c))
        z.append(err[-1] / res.drift_sd_ppm)
    z = np.asarray(z)
    assert 0.5 < np.sqrt(np.mean(z ** 2)) < 1.5 and np.mean(np.abs(z) < 3) >= 0.95
    assert np.sqrt(np.mean(np.square(err))) < CLOCK_PRIOR_SD_PPM  # better than the prior alone


def test_locked_led_is_not_claimed_sharper_than_it_is():
    """An LED locked to the mo-cap flashes at one phase of its samples: the edges then leave a whole
    mo-cap frame of offset open, however long the recording, and the window says so."""
    c = clocks_for(23, 120.0, led_ppm=0.0)
    res, rep = sync_on_signal(signal(c), c.video_fps, "Cam3", mocap_import(c), Limits())
    lo, hi = rep.figures["edge_window_ms"]
    assert hi - lo > 7.0
    err = map_error_ms(res, c)
    assert np.abs(err).max() <= max(-lo, hi) + 0.5


def test_wrong_exposure_is_flagged_or_stays_honest():
    c = clocks_for(24, 120.0, exposure_share=0.4)
    res, rep = sync_on_signal(signal(c), c.video_fps, "Cam4", mocap_import(c), replace(Limits(), exposure=1.0))
    fit = res.edge_fit
    if fit.miss > ledsync.EDGE_MISS_FRAMES:
        assert not res.drift_identified and any("no line passes through every LED edge" in w for w in rep.warnings)
    with_truth = replace(Limits(), exposure=0.4)
    res2, _ = sync_on_signal(signal(c), c.video_fps, "Cam4", mocap_import(c), with_truth)
    assert res2.edge_fit.miss < 0.05


def with_bird_over_switch_on(c, s, flash: int = 2):
    """``s`` with a bird over the LED from just before a flash's switch-on for 4 frames (the lit shares as
    measured on a rendered 60 s session, seed 8801 Cam2: its switch-on read 0.6 frame late)."""
    tv, _ = true_edges(c)
    k = int(np.ceil(tv[flash, 0] + 0.5))  # the first frame exposed wholly after the switch-on
    s = s.copy()
    s[k - 1:k + 3] = np.rint(120 + 135 * np.array([0.25, 0.58, 0.55, 0.5]))
    return s, k


@pytest.mark.parametrize("seed, seconds, flash", [(43, 60.0, 2), (33, 60.0, 2), (34, 60.0, 2), (34, 10.0, 1)])
def test_a_bird_over_the_led_at_one_switch_on_leaves_that_edge_out(seed, seconds, flash):
    """One switch-on read frames off must neither refuse the camera (60 s seed 43: 'a flash is 25.9 ms off
    the fit') nor move the whole-period shift (seeds 33, 34: 5 s off) nor the map (10 s seed 34: 19 ms off), as
    they did when its onset and edge went into the fits."""
    c = clocks_for(seed, seconds)
    clean, _ = sync_on_signal(signal(c), c.video_fps, "Cam2", mocap_import(c), Limits())
    bird, k = with_bird_over_switch_on(c, signal(c), flash)
    row = video_edges(bird).edges[flash]
    assert np.isnan(row[:2]).all() and np.isfinite(row[2:]).all()  # its switch-on not timed, its switch-off kept
    res, rep = sync_on_signal(bird, c.video_fps, "Cam2", mocap_import(c), Limits())
    assert res.shift == clean.shift and np.array_equal(res.sync.video_frames, clean.sync.video_frames)
    assert np.abs(map_error_ms(res, c) - map_error_ms(clean, c)).max() < 1.0
    assert rep.figures["max_abs_residual_ms"] < Limits().flash_residual_ms
    said = [w for w in rep.warnings if "is not timed" in w]
    assert len(said) == 1 and any(f"video frame(s) {f} " in said[0] for f in (k - 1, k)), rep.warnings
