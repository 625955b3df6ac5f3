"""The markers found in the video sit off the mo-cap's ball centres (a lit top): the clicks tell by how much."""

import numpy as np

from pop3d.assemble.centreshift import marker_centre_shift, shifted_observations, with_shifted_copy
from pop3d.calib.extrinsics import CameraObservations
from pop3d.calib.posetime import fit_pose_time
from pop3d.calib.synccheck import interpolate_points
from pop3d.camera import Camera
from pop3d.synth.rig import look_at

K = np.array([[1310.0, 0, 960.0], [0, 1310.0, 540.0], [0, 0, 1]])
SIZE = (1920, 1080)
RATE = 100.0
LIT_TOP_MM = np.array([0.3, -0.2, 2.5])  # where the finder puts a ball's centre against the mo-cap's


def _cameras():
    out = []
    for ang in (35, 125, 215, 305):
        a = np.radians(ang)
        rvec, tvec = look_at([3200 * np.cos(a), 3200 * np.sin(a), 1550.0], np.zeros(3))
        out.append(Camera(K, np.zeros(5), rvec, tvec, SIZE, f"Cam{len(out) + 1}"))
    return out


def _walk(seconds=10.0, markers=16, seed=4):
    """(T, M, 3) world mm: markers on two birds walking over a 0.6 m patch of the floor."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(RATE * seconds)) / RATE
    off = rng.normal(0, 25, (markers, 3))
    bird = np.arange(markers) % 2
    cx = np.where(bird, 300.0, -250.0)[None] + 150 * np.sin(0.4 * t[:, None] + bird)
    cy = np.where(bird, -200.0, 150.0)[None] + 120 * np.cos(0.3 * t[:, None] + bird)
    cz = 150 + 40 * np.sin(3.0 * t[:, None] + off[:, 0] / 10)  # head bobs
    return np.stack([cx, cy, cz], -1) + off[None]


def _session(seed=9):
    """True cameras, their first poses (20 mm and 0.2 deg off), observations (30 clicks with 1 px noise on the
    ball centres, then 2000 found markers with 0.3 px noise on the lit top), click counts, and the points."""
    rng = np.random.default_rng(seed)
    pts = _walk()
    T, M = pts.shape[:2]
    true, start, obs, n_clicks = _cameras(), [], [], []
    for cam in true:
        rows = []
        for n, sigma, shift in ((30, 1.0, np.zeros(3)), (2000, 0.3, LIT_TOP_MM)):
            mf = rng.uniform(2, T - 3, n)
            col = rng.integers(0, M, n)
            X = interpolate_points(pts[:, col], 0, mf)[np.arange(n), np.arange(n)] + shift
            rows.append((mf, col, cam.project(X) + rng.normal(0, sigma, (n, 2))))
        obs.append(CameraObservations(*(np.concatenate([a, b]) for a, b in zip(*rows))))
        n_clicks.append(30)
        dr = rng.normal(size=3)
        start.append(cam.with_pose(cam.rvec + dr / np.linalg.norm(dr) * np.radians(0.2),
                                   cam.tvec + rng.normal(0, 20 / np.sqrt(3), 3)))
    return true, start, obs, n_clicks, pts


def test_the_lit_top_is_found_from_the_clicks_and_the_poses_freed_of_it():
    """The markers found sit 2.5 mm above the mo-cap's centres: posed on them as they are, every camera centre
    moves by about that much (the whole reconstruction would be off); the clicks give the shift within 0.7 mm,
    their stated 1-sigma covers it, and on the moved markers what the cameras shared is gone (their mean centre
    error less than half of it), each within its stated scatter."""
    true, start, obs, n_clicks, pts = _session()
    bounds = [(-5.0, 5.0)] * len(true)
    as_found = [fit_pose_time(c, o, pts, 0, RATE, b).camera for c, o, b in zip(start, obs, bounds)]
    off = np.array([c.center - t.center for c, t in zip(as_found, true)])
    assert np.linalg.norm(off.mean(0)) > 1.5  # every camera carries the lit top

    cs = marker_centre_shift(start, obs, n_clicks, pts, 0, RATE, bounds)
    assert cs is not None and cs.n_clicks >= 100
    err = cs.shift_mm - LIT_TOP_MM
    assert np.linalg.norm(err) < 0.7, (cs.shift_mm, cs.sd_mm)
    assert np.all(np.abs(err) < 4 * cs.sd_mm + 0.05) and np.all(cs.sd_mm < 0.7)
    ext = with_shifted_copy(pts, cs.shift_mm)
    fits = [fit_pose_time(cam, shifted_observations(o, n, pts.shape[1]), ext, 0, RATE, b)
            for cam, o, n, b in zip(start, obs, n_clicks, bounds)]
    moved = np.array([f.camera.center - t.center for f, t in zip(fits, true)])
    assert np.linalg.norm(moved.mean(0)) < 0.5 * np.linalg.norm(off.mean(0))  # what all cameras shared is gone
    for f, d in zip(fits, moved):  # each is left with its own scatter, as its 1-sigma says
        assert np.linalg.norm(d) < 3 * f.centre_sd_mm + 0.3 and abs(f.lag_ms) < 0.3


def test_no_shift_claimed_without_clicks_that_fit():
    """Clicks that fit nowhere (all 50 px off) and no markers found: no shift (None), nothing made up."""
    true, start, obs, n_clicks, pts = _session(seed=2)
    bad = [CameraObservations(o.mocap_frames, o.columns, np.r_[o.px[:n] + 50.0, o.px[n:]])
           for o, n in zip(obs, n_clicks)]
    assert marker_centre_shift(start, bad, n_clicks, pts, 0, RATE, [(-5.0, 5.0)] * 4) is None
    only_clicks = [CameraObservations(o.mocap_frames[:n], o.columns[:n], o.px[:n]) for o, n in zip(obs, n_clicks)]
    assert marker_centre_shift(start, only_clicks, n_clicks, pts, 0, RATE, [(-5.0, 5.0)] * 4) is None
