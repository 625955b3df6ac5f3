"""The ray-geometry refusal of keypoint templates: P(error > 2 E) from the covariance (issue 12).

A keypoint seen by two cameras at a small angle has a covariance that is long along
the rays' depth; its RMS uncertainty stays under the refuse level while the chance of
an error over 10 mm is not small. The rule refuses it; the same clicks from a wide pair
are placed.
"""

import numpy as np
import pytest
from pipeline_rig import INTRINSICS, cv_project, look_at
from scipy.integrate import quad
from scipy.stats import chi2, norm

from pop3d.camera import Camera
from pop3d.errors import Pop3dError
from pop3d.geometry import rodrigues_to_matrix
from pop3d.pipeline.template import body_noise, solve_templates
from pop3d.pipeline.template_files import read_template_json, write_template_json
from pop3d.pipeline.template_levels import TemplateLevels, tail_probability


def test_tail_probability_equals_the_closed_forms():
    # isotropic sigma: |d|^2 / sigma^2 is chi-square with 3 dof
    for s in (1.0, 3.0, 5.0, 8.0):
        assert tail_probability(np.eye(3) * s**2, 10.0) == pytest.approx(chi2.sf(100.0 / s**2, 3), abs=1e-12)
    # one long axis: |d| ~ |N(0, s^2)| (the two 1e-6 mm^2 axes add 3e-9)
    for s in (2.0, 5.0, 6.0):
        cov = np.diag([1e-6, 1e-6, s**2])
        assert tail_probability(cov, 10.0) == pytest.approx(2 * norm.sf(10.0 / s), abs=1e-8)
    # two equal axes: |d|^2 / s^2 is chi-square with 2 dof, exp(-r^2 / 2 s^2)
    assert tail_probability(np.diag([16.0, 16.0, 0.0]), 10.0) == pytest.approx(np.exp(-100 / 32), abs=1e-12)


def _imhof_quadpack(lam) -> float:
    """P(sum lam_j z_j^2 > 1) by Imhof's (1961) integral, its oscillating tail by QUADPACK's Fourier rule."""
    def theta(u):
        return 0.5 * np.arctan(lam * u).sum()

    def rho(u):
        return np.prod((1.0 + (lam * u) ** 2) ** 0.25)

    head = quad(lambda u: np.sin(theta(u) - 0.5 * u) / (u * rho(u)), 0.0, 1.0, epsabs=1e-14, limit=200)[0]
    cos_part = quad(lambda u: np.sin(theta(u)) / (u * rho(u)), 1.0, np.inf, weight="cos", wvar=0.5,
                    epsabs=1e-12, limlst=200)[0]
    sin_part = quad(lambda u: np.cos(theta(u)) / (u * rho(u)), 1.0, np.inf, weight="sin", wvar=0.5,
                    epsabs=1e-12, limlst=200)[0]
    return 0.5 + (head + cos_part - sin_part) / np.pi


def test_tail_probability_equals_imhofs_integral_at_every_spread():
    # eigenvalues of cov / r^2 from 1e-3 to 3, up to 3000 times apart (two views at a small angle and beyond)
    rng = np.random.default_rng(11)
    lam = np.sort(np.exp(rng.uniform(np.log(1e-3), np.log(3.0), (40, 3))), axis=1)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    cov = np.einsum("ij,nj,kj->nik", Q, lam * 10.0**2, Q)
    want = np.array([_imhof_quadpack(lv) for lv in lam])
    assert np.abs(tail_probability(cov, 10.0) - want).max() < 1e-9


def test_tail_probability_of_a_rotated_covariance_and_nan():
    rng = np.random.default_rng(4)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    cov = Q @ np.diag([3.6, 4.4, 30.0]) @ Q.T
    z = rng.standard_normal((400_000, 3)) @ np.linalg.cholesky(cov).T
    mc = (np.linalg.norm(z, axis=1) > 10.0).mean()
    got = tail_probability(np.stack([cov, np.full((3, 3), np.nan)]), 10.0)
    assert got[0] == pytest.approx(mc, abs=2e-3) and np.isnan(got[1])


def test_same_rms_long_axis_is_refused_round_one_is_not():
    lv = TemplateLevels()
    u = 5.8  # under the refuse level 6.93 mm
    round_cov = np.eye(3) * u**2 / 3
    long_cov = np.diag([1.9**2, 2.1**2, u**2 - 1.9**2 - 2.1**2])
    p = tail_probability(np.stack([round_cov, long_cov]), lv.beyond_mm)
    assert p[0] < lv.max_beyond_p < p[1]
    assert list(lv.refuses([u, u], p)) == [False, True]
    assert lv.to_dict()["beyond_mm"] == 10.0 and lv.to_dict()["max_beyond_p"] == 0.05
    assert TemplateLevels.from_budget(4.0).beyond_mm == 8.0
    with pytest.raises(Pop3dError):
        TemplateLevels(max_beyond_p=0.0)


def _pair(separation_mm):
    """Two 4K cameras 2.5 m from the birds, ``separation_mm`` apart, looking at the same point."""
    fx, fy, cx, cy, _ = INTRINSICS[0]
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    cams = []
    for i, x in enumerate((-separation_mm / 2, separation_mm / 2)):
        rvec, tvec = look_at(np.array([x, -2500.0, 1500.0]), np.array([0.0, 500.0, 150.0]))
        cams.append(Camera(K, np.zeros(5), rvec, tvec, (3840, 2160), f"Cam{i + 1}"))
    return cams


def _solve(cams, sigma_px, seed=0, n_frames=5, tail=True):
    rng = np.random.default_rng(seed)
    markers = rng.normal(0, 15, (1, 1, 4, 3))
    truth = np.array([[[30.0, 10.0, 5.0]]])
    R = rodrigues_to_matrix(rng.normal(0, 0.15, (n_frames, 1, 1, 3)))
    t = np.stack([rng.uniform(-200, 200, (n_frames, 1, 1)), rng.uniform(300, 700, (n_frames, 1, 1)),
                  rng.uniform(100, 200, (n_frames, 1, 1))], -1)
    X = np.einsum("fbjik,bjk->fbji", R, truth) + t
    clicks = np.stack([cv_project(c, X.reshape(-1, 3)).reshape(n_frames, 1, 1, 2) for c in cams])
    clicks += rng.normal(0, sigma_px, clicks.shape)
    noise = body_noise(markers, np.full((100, 1, 1), 0.05), np.full((100, 1, 1), 4))
    return solve_templates(clicks, R, t, np.array([0]), cams, noise, birds=["b"], keypoints=["hd_beak"],
                           sigma_click_px=sigma_px, tail=tail)


def test_narrow_pair_is_refused_with_the_reason_wide_pair_is_placed(tmp_path):
    lv = TemplateLevels()
    narrow = _solve(_pair(300.0), 3.0)
    assert narrow.status[0, 0] == "refused"
    assert narrow.uncertainty_mm[0, 0] <= lv.refuse_mm  # the RMS level alone would have placed it
    assert narrow.p_beyond[0, 0] > lv.max_beyond_p
    axes = np.sqrt(np.linalg.eigvalsh(narrow.cov[0, 0]))
    assert axes[2] > 3 * axes[1]  # long along the depth of the pair
    assert narrow.reason[0, 0].startswith("P(error > 10 mm) = ") and "small angle" in narrow.reason[0, 0]
    assert np.isnan(narrow.points[0, 0]).all()
    wide = _solve(_pair(4000.0), 3.0)
    assert wide.status[0, 0] == "good" and wide.p_beyond[0, 0] < 1e-3
    p = write_template_json(tmp_path / "b.template.json", "b", ["hd_beak"], narrow, 0)
    pts, st = read_template_json(p, with_status=True)
    assert pts == {} and st == {"hd_beak": "refused"}


def test_placed_keypoints_obey_the_tail_limit():
    for sep, sigma in ((300.0, 2.0), (600.0, 3.0), (1000.0, 3.0), (1000.0, 4.0)):
        sol = _solve(_pair(sep), sigma, seed=int(sep + sigma))
        placed = sol.placed[0, 0]
        assert placed == (sol.p_beyond[0, 0] <= 0.05 and sol.uncertainty_mm[0, 0] <= TemplateLevels().refuse_mm)


def test_without_the_tail_rule_only_u_decides_and_the_cost_is_the_same():
    cams = _pair(300.0)
    with_rule = _solve(cams, 3.0)
    without = _solve(cams, 3.0, tail=False)
    assert with_rule.status[0, 0] == "refused" and without.status[0, 0] == "uncertain"
    assert np.isnan(without.p_beyond[0, 0])
    assert without.cost == pytest.approx(with_rule.cost)



def test_tail_with_an_estimated_noise_scale_is_the_scale_mixture():
    # cov's scale estimated with dof degrees of freedom: the true cov is cov * dof / chi2_dof
    rng = np.random.default_rng(8)
    cov = np.diag([2.0**2, 2.2**2, 4.5**2])
    dof = 60
    f = dof / rng.chisquare(dof, 200_000)
    z = rng.standard_normal((200_000, 3)) * np.sqrt(np.diag(cov)) * np.sqrt(f)[:, None]
    mc = (np.linalg.norm(z, axis=1) > 10.0).mean()
    known = tail_probability(cov, 10.0)
    estimated = tail_probability(cov, 10.0, dof=dof)
    assert estimated == pytest.approx(mc, abs=2e-3)
    assert estimated > known * 1.05  # an estimated scale widens the tail
    assert tail_probability(cov, 10.0, dof=np.inf) == known
    assert tail_probability(cov, 10.0, dof=1e7) == pytest.approx(known, abs=1e-4)
