"""Another bird's keypoints moved into this bird's body frame (``pop3d.pipeline.template_align``).

The body-plan prior of birds whose ``.mp`` frames are each their own rests on it: the moved
point must land where the truth is, with a covariance that says how far off it may be.
"""

import numpy as np

from pop3d.geometry import rodrigues_to_matrix
from pop3d.pipeline.template import CHI2_3_90
from pop3d.pipeline.template_align import aligned_point, rigid_fit

PLAN = np.array([[36.0, 0, 0], [18, 0, 5.5], [3, 9.9, 4], [3, -9.9, 4],  # head
                 [35, 40, -34], [35, -40, -34], [73, 0, -33], [50, 0, -96], [-88, 0, -34]])  # backpack
KB = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1])


def _covariances(rng, n):
    """(n, 3, 3) mm^2: 1.0-2.5 mm along random axes (templates are rarely round)."""
    Q = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    sd = rng.uniform(1.0, 2.5, (n, 3))
    return np.einsum("nij,nj,nkj->nik", Q, sd**2, Q)


def test_a_known_similarity_is_recovered():
    rng = np.random.default_rng(0)
    src = PLAN[4:]
    s, R, t = 1.07, rodrigues_to_matrix(np.array([0.4, -1.1, 0.7])), np.array([12.0, -30.0, 5.0])
    dst = s * src @ R.T + t
    C = _covariances(rng, len(src))
    fit = rigid_fit(src, dst, lambda s_, R_: C + s_**2 * np.einsum("ij,njk,lk->nil", R_, C, R_))
    assert fit is not None
    s1, R1, t1, H = fit
    assert abs(s1 - s) < 1e-9 and np.allclose(R1, R, atol=1e-9) and np.allclose(t1, t, atol=1e-7)
    assert H.shape == (7, 7) and np.all(np.linalg.eigvalsh(H) > 0)


def test_moved_points_are_where_their_covariance_says():
    """Two birds 4% apart in size, each body in a frame of its own, templates with 1-2.5 mm errors: every
    keypoint of one moved onto the other (its own left out) against the other's truth."""
    rng = np.random.default_rng(1)
    m2, none = [], 0
    for _ in range(300):
        size = rng.normal(1.0, 0.04, 2)
        Q = rodrigues_to_matrix(rng.normal(0, 1.5, (2, 3)))
        c = rng.normal(0, 30, (2, 3))
        truth = np.einsum("bij,bkj->bki", Q, PLAN[None] * size[:, None, None]) + c[:, None]
        cov = _covariances(rng, 18).reshape(2, 9, 3, 3)
        err = np.einsum("bkij,bkj->bki", np.linalg.cholesky(cov), rng.standard_normal((2, 9, 3)))
        p, have = truth + err, np.ones((2, 9), bool)
        for k in range(9):
            a = aligned_point(p, cov, have, np.nonzero(KB == KB[k])[0], 0, 1, k)
            if a is None:  # an eye's three others (beak, nose, other eye) are 2.9 mm from a line: noise may close it
                none += 1
                continue
            # bird 1 moved into bird 0's frame estimates bird 0's keypoint, up to their shapes (identical here)
            d = a.mean - truth[0, k]
            m2.append(float(d @ np.linalg.solve(a.cov, d)))
    m2 = np.array(m2)
    assert none < 0.03 * 2700
    assert 2.6 < m2.mean() < 3.4
    assert 0.86 < np.mean(m2 <= CHI2_3_90) < 0.94


def test_no_fit_on_points_along_a_line_or_at_an_absurd_scale():
    rng = np.random.default_rng(2)
    line = np.array([[0.0, 0, 0], [10, 0, 0.5], [20, 0.3, 0], [30, 0, 0]])
    C = _covariances(rng, 4)

    def S(s, R):
        return C + s**2 * np.einsum("ij,njk,lk->nil", R, C, R)

    assert rigid_fit(line, line + 5.0, S) is None  # the rotation about the line is free
    assert rigid_fit(PLAN[4:8], 2.0 * PLAN[4:8], S) is None  # one bird twice the other: not one species
    assert rigid_fit(PLAN[4:8], 2.0 * PLAN[4:8], S, scaled=False) is not None
    p = np.stack([PLAN, PLAN])
    cov = np.broadcast_to(np.eye(3), (2, 9, 3, 3))
    have = np.ones((2, 9), bool)
    have[1, 1] = False  # bird 1's nose not fixed: the beak of the head has two others left, too few
    assert aligned_point(p, cov, have, np.arange(4), 0, 1, 0) is None
    assert aligned_point(p, cov, have, np.arange(4, 9), 0, 1, 4) is not None
