"""The closed-form rotation (Horn / QCP) of the rigid fit against the SVD it replaced."""

import numpy as np
from scipy.spatial.transform import Rotation

from pop3d.pipeline import kabsch as kb


def _svd_rotation(H):
    """The Arun / Umeyama SVD solution, as pop3d computed it before the closed form."""
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.transpose(0, 2, 1) @ U.transpose(0, 2, 1)))
    d[d == 0] = 1.0
    D = np.ones((len(d), 3))
    D[:, 2] = d
    return (Vt.transpose(0, 2, 1) * D[:, None, :]) @ U.transpose(0, 2, 1)


def _bound(H):
    return 2.0 * np.sqrt((H * H).sum((1, 2)))  # >= sqrt(3) |H|_F >= the top eigenvalue


def test_random_cross_covariances_match_svd():
    H = np.random.default_rng(0).normal(size=(5000, 3, 3))  # half of them with det(H) < 0: reflection guard
    R = kb.rotation_of(H, _bound(H))
    assert np.abs(R - _svd_rotation(H)).max() < 1e-11
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_three_marker_and_noisy_fits_match_svd():
    rng = np.random.default_rng(1)
    T = 4000
    tmpl = rng.normal(0, 20, (4, 3))
    meas = np.einsum("tij,mj->tmi", Rotation.random(T, random_state=2).as_matrix(), tmpl)
    meas += rng.normal(0, 0.3, meas.shape) + rng.normal(0, 2000, (T, 1, 3))
    meas[: T // 2, 0] = np.nan  # 3 markers: H has rank 2
    fit = kb.kabsch(tmpl, meas)
    w = np.isfinite(meas).all(-1)
    a = np.where(w[..., None], tmpl, 0.0)
    ac = (a - a.sum(1, keepdims=True) / w.sum(1)[:, None, None]) * w[..., None]
    b = np.where(w[..., None], meas, 0.0)
    bc = (b - b.sum(1, keepdims=True) / w.sum(1)[:, None, None]) * w[..., None]
    assert np.abs(fit.R - _svd_rotation(np.einsum("tmi,tmj->tij", ac, bc))).max() < 1e-11


def test_ill_conditioned_frames_fall_back_to_the_svd():
    rng = np.random.default_rng(3)
    H = np.zeros((6, 3, 3))
    H[1] = np.diag([5.0, 5.0, -5.0])  # top eigenvalue of Horn's matrix is double
    H[2] = np.diag([3.0, 2.0, 0.0])  # rank 2
    H[3] = np.outer(rng.normal(size=3), rng.normal(size=3))  # rank 1: the rotation about one axis is free
    H[4] = np.diag([1e-9, 1e-9, 1e-9])
    H[5] = rng.normal(size=(3, 3))
    R = kb.rotation_of(H, _bound(H))
    assert np.isfinite(R).all() and np.allclose(np.linalg.det(R), 1.0)
    ref = _svd_rotation(H)
    for i in (0, 2, 4, 5):  # unique optimum: the same rotation
        assert np.abs(R[i] - ref[i]).max() < 1e-9, i
    for i in (1, 3):  # several optima: any is optimal, the SVD's is what the fallback gives
        assert np.trace(R[i] @ H[i].T) >= np.trace(ref[i] @ H[i].T) - 1e-9
