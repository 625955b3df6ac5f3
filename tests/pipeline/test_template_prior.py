"""The body-plan prior of keypoint templates (issue 12): the session's other birds.

Birds of one species carry a keypoint at nearly the same place in the body frame;
they differ mostly by size. A keypoint the clicks fix poorly along one axis borrows
from the other birds; one they fix well must not move; the combined covariances must
stay calibrated; birds that share no body plan get no prior.
"""

import json

import numpy as np
import pytest
from pipeline_rig import cv_project, rig
from test_pipeline_template import KB

from pop3d.geometry import rodrigues_to_matrix
from pop3d.pipeline.template import CHI2_3_90, R90_PER_RMS, body_noise, read_template_json, solve_templates, write_template_json
from pop3d.pipeline.template_prior import PRIOR_MAX_BEYOND_P, body_plan_prior, combine_prior

PLAN = np.array([[36.0, 0, 0], [18, 0, 5.5], [3, 9.9, 4], [3, -9.9, 4],  # head
                 [35, 40, -34], [35, -40, -34], [73, 0, -33], [50, 0, -96], [-88, 0, -34]])  # backpack


def _birds(rng, B, scale_sd=0.04):
    """(B, K, 3) true keypoints: one body plan, each bird scaled."""
    return PLAN[None] * rng.normal(1.0, scale_sd, (B, 1, 1))


def _estimates(rng, truth, long_share=0.3):
    """Noisy clicks-only estimates: round 1.2 mm, or (``long_share`` of them) 1.5, 1.5, 6 mm along a random axis."""
    B, K, _ = truth.shape
    sd = np.where(rng.random((B, K, 1)) < long_share, [1.5, 1.5, 6.0], [1.2, 1.2, 1.2])
    Q = np.linalg.qr(rng.normal(size=(B, K, 3, 3)))[0]
    cov = np.einsum("bkij,bkj,bklj->bkil", Q, sd**2, Q)
    err = np.einsum("bkij,bkj->bki", Q, sd * rng.standard_normal((B, K, 3)))
    return truth + err, cov


@pytest.mark.parametrize("B", [2, 4])
def test_prior_shrinks_the_long_axes_and_stays_calibrated(B):
    rng = np.random.default_rng(B)
    m2, before, after = [], [], []
    for _ in range(300):
        truth = _birds(rng, B)
        p, cov = _estimates(rng, truth)
        prior = body_plan_prior(p, cov, np.ones((B, 9), bool))
        assert prior.used.all()
        q, post = combine_prior(p.reshape(-1, 3), cov.reshape(-1, 3, 3), prior, prior.used)
        d = q - truth.reshape(-1, 3)
        m2 += list(np.einsum("mi,mi->m", d, np.linalg.solve(post, d[..., None])[..., 0]))
        long = np.linalg.eigvalsh(cov.reshape(-1, 3, 3))[:, -1] > 30
        before += list(np.linalg.norm(p.reshape(-1, 3) - truth.reshape(-1, 3), axis=1)[long])
        after += list(np.linalg.norm(d, axis=1)[long])
    m2 = np.array(m2)
    assert 2.4 < m2.mean() < 3.3  # calibrated, if anything cautious (the spread is taken at +1 standard error)
    assert 0.88 < np.mean(m2 <= CHI2_3_90) < 0.97
    assert np.sqrt(np.mean(np.square(after))) < 0.8 * np.sqrt(np.mean(np.square(before)))


def test_a_well_determined_keypoint_is_not_pulled():
    rng = np.random.default_rng(7)
    shifts = []
    for _ in range(200):
        truth = _birds(rng, 3)
        p, cov = _estimates(rng, truth)
        cov[0, 0] = np.eye(3) * 0.3**2  # bird 0's beak: fixed to 0.3 mm by its clicks
        p[0, 0] = truth[0, 0] + rng.normal(0, 0.3, 3)
        prior = body_plan_prior(p, cov, np.ones((3, 9), bool))
        q, post = combine_prior(p.reshape(-1, 3), cov.reshape(-1, 3, 3), prior, prior.used)
        shifts.append(np.linalg.norm(q[0] - p[0, 0]))
        assert np.sqrt(np.trace(post[0])) > 0.9 * np.sqrt(np.trace(cov[0, 0]))
    rms = 0.3 * np.sqrt(3)  # its own RMS uncertainty, 0.52 mm; the others' spread is 2-10 times that
    assert np.mean(shifts) < 0.15 * rms and np.max(shifts) < 0.5 * rms


def test_no_prior_from_one_bird_or_from_birds_without_a_common_plan():
    rng = np.random.default_rng(3)
    p, cov = _estimates(rng, _birds(rng, 1))
    assert not body_plan_prior(p, cov, np.ones((1, 9), bool)).used.any()
    p, cov = _estimates(rng, rng.normal(0, 60, (3, 9, 3)))  # every bird its own frame
    unrelated = body_plan_prior(p, cov, np.ones((3, 9), bool))
    assert not unrelated.used.any() and unrelated.kappa.max() > 0.25
    p, cov = _estimates(rng, _birds(rng, 2))
    have = np.ones((2, 9), bool)
    have[1, 4] = False  # bird 1's shoulder not fixed by its clicks: it informs nobody
    prior = body_plan_prior(p, cov, have)
    assert not prior.used[4] and prior.used[9 + 4]


def _plan_session(cams, seed, B=3, n_frames=5, sigma=1.0):
    """Clicks of B birds sharing one body plan (sizes 4% apart), exact poses, a small marker noise model."""
    rng = np.random.default_rng(seed)
    kp = _birds(rng, B)
    R = rodrigues_to_matrix(rng.normal(0, 1.0, (n_frames, B, 2, 3)))
    t = np.stack([rng.uniform(-700, 700, (n_frames, B, 2)), rng.uniform(0, 1400, (n_frames, B, 2)),
                  rng.uniform(100, 250, (n_frames, B, 2))], -1)
    X = np.einsum("fbkij,bkj->fbki", R[:, :, KB], kp) + t[:, :, KB]
    clicks = np.full((len(cams), n_frames, B, 9, 2), np.nan)
    for c, cam in enumerate(cams):
        px = cv_project(cam, X.reshape(-1, 3)).reshape(n_frames, B, 9, 2)
        W, H = cam.size
        inside = (px[..., 0] >= 0) & (px[..., 0] <= W) & (px[..., 1] >= 0) & (px[..., 1] <= H)
        clicks[c] = np.where(inside[..., None], px + rng.normal(0, sigma, px.shape), np.nan)
    clicks[2:, :, 0, 7] = np.nan  # bird 0's bottom keel clicked by two cameras only
    noise = body_noise(rng.normal(0, 15, (B, 2, 4, 3)), np.full((10, B, 2), 0.2), np.full((10, B, 2), 4))
    return clicks, R, t, noise, kp


def test_solve_states_the_prior_in_the_side_file(tmp_path):
    cams = rig()
    clicks, R, t, noise, truth = _plan_session(cams, 5)
    off = solve_templates(clicks, R, t, KB, cams, noise, sigma_click_px=1.0, body_prior=False)
    on = solve_templates(clicks, R, t, KB, cams, noise, sigma_click_px=1.0)  # default BODY_PLAN_PRIOR: on
    assert off.prior is None and on.prior is not None and on.prior.used.all()
    assert on.prior.kappa.max() < 0.25
    # every point stays within its own 90% error radius, the errors shrink (the birds are as alike as the
    # clicks are precise here), the two-camera keel most
    assert (np.linalg.norm(on.points - off.points, axis=-1) < R90_PER_RMS * off.uncertainty_mm).all()
    err_on, err_off = (np.linalg.norm(s.points - truth, axis=-1) for s in (on, off))
    assert err_on.mean() < 0.9 * err_off.mean()
    assert np.trace(on.cov[0, 7]) < 0.8 * np.trace(off.cov[0, 7])
    path = write_template_json(tmp_path / "b.template.json", "b", [str(k) for k in range(9)], on, 0)
    doc = json.loads(path.read_text())
    assert doc["body_prior"]["kappa_along"] == round(float(on.prior.kappa[0]), 5)
    assert len(doc["keypoints"]["7"]["prior"]["sd_mm"]) == 3
    assert "body-plan prior" in on.reason[0, 7] or on.status[0, 7] == "refused"
    path_off = write_template_json(tmp_path / "c.template.json", "c", [str(k) for k in range(9)], off, 0)
    assert "prior" not in path_off.read_text()  # without the prior the file is as before
    assert read_template_json(path)["7"] is not None or on.status[0, 7] == "refused"


def test_a_keypoint_with_the_prior_is_held_to_the_stricter_tail_limit():
    cams = rig()
    clicks, R, t, noise, _ = _plan_session(cams, 0, sigma=8.0)  # coarse clicks: the two-camera keel at 2.8%
    sol = solve_templates(clicks, R, t, KB, cams, noise, sigma_click_px=8.0)
    used = sol.prior.used.reshape(sol.status.shape)
    placed = sol.status != "refused"
    assert used.all() and placed.any()
    assert (sol.p_beyond[placed] <= PRIOR_MAX_BEYOND_P).all()
    held = ~placed & (sol.p_beyond > PRIOR_MAX_BEYOND_P) & (sol.p_beyond <= sol.levels.max_beyond_p)
    assert held.any()  # placed at the levels' 5%, refused at the prior's 1%
    assert all("> 1%" in r for r in sol.reason[held])
    assert json.loads(json.dumps(sol.prior.to_dict()))["max_beyond_p"] == PRIOR_MAX_BEYOND_P


def _own_frames(R, t, rng):
    """The same world points in body frames of each bird's own: x' = Q x + s per bird and body."""
    B = R.shape[1]
    Q = rodrigues_to_matrix(rng.normal(0, 1.5, (B, 2, 3)))
    s = rng.normal(0, 25, (B, 2, 3))
    R2 = np.einsum("fbnij,bnkj->fbnik", R, Q)  # world = R Q^T (x' - s) + t
    return R2, t - np.einsum("fbnij,bnj->fbni", R2, s), Q, s


def test_birds_in_frames_of_their_own_are_moved_onto_each_other():
    """Each bird's body frames turned and moved at random (as ``pop3d assemble`` writes ``.mp`` about each bird's
    markers): the frames as given share no body plan, the birds moved onto each other by their other keypoints do,
    and the prior stays calibrated."""
    cams = rig()
    m2, on_err, off_err = [], [], []
    for seed in range(4):
        clicks, R, t, noise, truth = _plan_session(cams, 20 + seed)
        rng = np.random.default_rng(seed)
        R2, t2, Q, s = _own_frames(R, t, rng)
        truth2 = np.einsum("bkij,bkj->bki", Q[:, KB], truth) + s[:, KB]
        on = solve_templates(clicks, R2, t2, KB, cams, noise, sigma_click_px=1.0)
        off = solve_templates(clicks, R2, t2, KB, cams, noise, sigma_click_px=1.0, body_prior=False)
        assert on.prior.frames_aligned and on.prior.used.any() and np.isfinite(on.prior.spread_mm)
        assert on.prior.to_dict()["frames_aligned"] and "similarity fit" in on.prior.to_dict()["rule"]
        ok = np.isfinite(on.points).all(-1) & np.isfinite(off.points).all(-1)
        d = on.points - truth2
        m2 += list(np.einsum("bki,bkij,bkj->bk", d, np.linalg.inv(np.where(ok[..., None, None], on.cov, np.eye(3))), d)[ok])
        on_err += list(np.linalg.norm(d, axis=-1)[ok])
        off_err += list(np.linalg.norm(off.points - truth2, axis=-1)[ok])
        assert not any("no body-plan prior" in p for p in on.problems)
    assert 1.5 < np.mean(m2) < 4.0
    assert np.sqrt(np.mean(np.square(on_err))) < 0.9 * np.sqrt(np.mean(np.square(off_err)))  # 0.59 against 0.72 mm


def test_birds_without_a_common_plan_get_no_prior_and_are_told_why():
    """Birds whose keypoints share no plan at all, in frames of their own: no prior either way, and a warning."""
    cams = rig()
    clicks, R, t, noise, _ = _plan_session(cams, 3)
    rng = np.random.default_rng(4)
    B = R.shape[1]
    kp = np.where(KB[None, :, None] == 1, rng.normal(0, 25, (B, 9, 3)), rng.normal(0, 70, (B, 9, 3)))
    X = np.einsum("fbkij,bkj->fbki", R[:, :, KB], kp) + t[:, :, KB]
    for c, cam in enumerate(cams):
        px = cv_project(cam, X.reshape(-1, 3)).reshape(X.shape[:-1] + (2,))
        clicks[c] = np.where(np.isfinite(clicks[c]), px + rng.normal(0, 1.0, px.shape), np.nan)
    own = solve_templates(clicks, R, t, KB, cams, noise, sigma_click_px=1.0)
    off = solve_templates(clicks, R, t, KB, cams, noise, sigma_click_px=1.0, body_prior=False)
    assert not own.prior.used.any() and own.prior.kappa.max() > 0.25 and not own.prior.frames_aligned
    assert np.allclose(np.nan_to_num(own.points), np.nan_to_num(off.points), atol=1e-6)
    assert any("no body-plan prior" in p and "no body plan is shared" in p for p in own.problems)
    c3, R3, t3, n3, _ = _plan_session(cams, 3)
    same = solve_templates(c3, R3, t3, KB, cams, n3, sigma_click_px=1.0)
    assert not any("no body-plan prior" in p for p in same.problems)
