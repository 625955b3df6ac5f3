"""Mo-cap markers found in the video: candidates against the floor texture, matched over the recording."""

import cv2
import numpy as np

from pop3d.assemble import blobs
from pop3d.camera import Camera
from pop3d.synth.render import encode_video, floor_texture

K = np.array([[873.0, 0, 640.0], [0, 873.0, 360.0], [0, 0, 1]])
SIZE = (1280, 720)


def _camera():
    centre = np.array([2600.0, -1800.0, 1550.0])
    z = -centre / np.linalg.norm(centre)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return Camera(K, np.zeros(5), cv2.Rodrigues(R)[0].ravel(), -R @ centre, SIZE, "Cam1")


def _birds(n_frames=300, seed=3):
    """(F, 16, 3) world mm: two birds walking, each with 4 backpack and 4 head markers 25-40 mm apart."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / 30.0
    body = np.array([[20, 20, 0], [-20, 20, 0], [20, -20, 0], [-25, -15, 5.0]])
    head = np.array([[15, 0, 0], [-12, 10, 0], [-12, -10, 0], [0, 0, 14.0]])
    out = []
    for b, (x0, y0, v) in enumerate([(-900, -300, 120), (700, 900, -90)]):
        c = np.stack([x0 + v * t, y0 + 0.5 * v * t, np.full_like(t, 180.0)], 1)
        ang = 0.4 * t + b
        rot = np.stack([np.stack([np.cos(ang), -np.sin(ang), 0 * t], -1), np.stack([np.sin(ang), np.cos(ang), 0 * t], -1),
                        np.stack([0 * t, 0 * t, 1 + 0 * t], -1)], -2)
        out.append(c[:, None] + np.einsum("fij,mj->fmi", rot, body))
        hc = c + np.einsum("fij,j->fi", rot, np.array([90.0, 0, 80]))
        out.append(hc[:, None] + np.einsum("fij,mj->fmi", rot, head) + rng.normal(0, 0.2, (n_frames, 4, 3)))
    return np.concatenate(out, axis=1)


def _projections(cam, X):
    """(uv (F, M, 2) px, expected ball radii (F, M) px) of the markers ``X`` (F, M, 3) world mm under ``cam``."""
    F, M = X.shape[:2]
    uv = cam.project(X.reshape(-1, 3)).reshape(F, M, 2)
    z = (X.reshape(-1, 3) @ cam.R.T + cam.tvec)[:, 2].reshape(F, M)
    return uv, cam.K[0, 0] * blobs.MARKER_RADIUS_MM / z


def _angle_deg(a, b):
    R = cv2.Rodrigues(a.rvec)[0] @ cv2.Rodrigues(b.rvec)[0].T
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def test_a_wrong_first_pose_is_corrected_and_clutter_left_out():
    """A first pose 0.3 deg and 25 mm off (several px, more than the markers' spacing), 85 % of the markers
    found with 0.3 px noise, plus a highlight 2.5 px beside a quarter of them and random blobs near the birds:
    the pose comes back within 2 mm / 0.02 deg, most markers clear of their neighbours are matched, almost no
    clutter."""
    rng = np.random.default_rng(7)
    cam = _camera()
    X = _birds()
    F, M = X.shape[:2]
    uv, rad = _projections(cam, X)
    seen = rng.random((F, M)) < 0.85
    f_true, m_true = np.nonzero(seen)
    px = [uv[f_true, m_true] + rng.normal(0, 0.3, (f_true.size, 2))]
    hl = rng.random(f_true.size) < 0.25
    px.append(uv[f_true[hl], m_true[hl]] + 2.5 * np.stack([np.cos(a := rng.uniform(0, 6.3, hl.sum())), np.sin(a)], 1))
    n_rand = 3 * F
    f_rand = rng.integers(0, F, n_rand)
    px.append(uv[f_rand, rng.integers(0, M, n_rand)] + rng.uniform(-8, 8, (n_rand, 2)))
    frames = np.concatenate([f_true, f_true[hl], f_rand])
    cands = blobs.Candidates(frames, np.concatenate(px), np.full(frames.size, 30.0))
    start = cam.with_pose(cam.rvec + np.radians(0.3) * np.array([0.6, -0.8, 0.0]), cam.tvec + [15.0, -10, 17])
    assert np.linalg.norm(start.project(X[0]) - uv[0], axis=1).min() > 3.0  # farther than the markers' spacing
    groups = np.repeat([0, 1], 8)
    found, posed = blobs.locate_markers(cands, start, (X, rad), np.arange(M) + 10, groups=groups)
    assert np.linalg.norm(posed.center - cam.center) < 2.0
    assert _angle_deg(posed, cam) < 0.02
    # markers whose blob cannot touch a neighbour's (nearest other projection two diameters away)
    d = np.linalg.norm(uv[:, :, None] - uv[:, None], axis=-1) + np.eye(M) * 1e9
    apart = d.min(-1)[f_true, m_true] >= 4 * rad[f_true, m_true]
    key_true = set(zip(f_true[apart].tolist(), (m_true[apart] + 10).tolist()))
    got = set(zip(found.frames.tolist(), found.columns.tolist()))
    assert len(got & key_true) > 0.75 * len(key_true)
    err = np.linalg.norm(found.px - cam.project(X[found.frames, found.columns - 10]), axis=1)
    assert np.mean(err > 1.5) < 0.02  # clutter and highlights left out
    assert found.stats["rms_px"] < 0.6


def test_candidates_stand_out_from_the_floor_texture(tmp_path):
    """Grey-white 3 px balls (lit from above) moving over the sand-and-shavings floor of the renderer, in an
    H.264 video: every ball is found within 1.5 px of its centre, its centre (taken on the full-resolution
    brightness, not on the 4:2:0 colour) scatters by under 0.15 px, and is offset only towards the lit top
    (its dark lower half is darker than the sand and does not count, as for a real marker lit from above:
    0.2-1 px up, under 0.1 px sideways; a constant offset along the light moves a camera's centre by a
    fraction of the ball's radius and does not turn it); the static floor texture gives no candidate."""
    rng = np.random.default_rng(4)
    tex = floor_texture(rng, 512)
    floor = cv2.resize(tex, (320, 240), interpolation=cv2.INTER_AREA)
    F = 40
    centres = np.stack([60 + 4.3 * np.arange(F), 80 + 2.1 * np.arange(F)], 1)[:, None] \
        + np.array([[0.0, 0.0], [90.0, 40.0], [20.0, 60.0]])  # (F, 3, 2), all inside the image
    frames = []
    yy, xx = np.mgrid[:240, :320]
    for k in range(F):
        img = floor.astype(np.float32)
        for cx, cy in centres[k]:
            d2 = (xx - cx) ** 2 + (yy - cy) ** 2
            ball = np.clip(1.6 - d2 / 2.2, 0, 1)[..., None]  # ~3 px across, soft edge
            shade = 0.55 + 0.45 * np.clip((cy - yy + 1.5) / 3.0, 0, 1)[..., None]  # the top lit
            img = img * (1 - ball) + ball * 240 * shade
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    video = tmp_path / "T-Cam1.mp4"
    encode_video(video, frames, (320, 240), crf=18)
    rad = np.full((F, 3), 1.5)
    cands = blobs.find_candidates(video, centres + rng.normal(0, 1.0, centres.shape), rad, search_px=6.0)
    errors, extra = [], 0
    for k in range(5, F - 5):
        got = cands.px[cands.frames == k]
        d = np.linalg.norm(got[:, None] - centres[k][None], axis=-1).reshape(-1, 3)
        assert d.size
        errors += list(got[d.argmin(0)] - centres[k])
        extra += int(np.sum(d.min(1) > 1.5))  # floor texture is in the static background
    errors = np.asarray(errors)
    assert np.all(np.linalg.norm(errors, axis=1) < 1.5), np.round(errors, 2)
    assert np.all(errors.std(0) < 0.15), errors.std(0)
    assert -1.0 < errors[:, 1].mean() < -0.2 and abs(errors[:, 0].mean()) < 0.1, errors.mean(0)
    assert extra <= 0.03 * errors.shape[0]  # the floor texture gives none (a ball's own second peak may)


def test_a_far_birds_bright_part_does_not_vote_for_its_markers():
    """A far bird whose balls are under 1.6 px across (not seen) but whose white cere is, 5-9 px below its
    markers in every frame (as at 1280x720, where it drew a camera 55 mm off): voting, the cere wins that
    bird's image shift and is matched for its markers (in this scene 766 matches and a pose 160 mm off).
    Balls under :data:`VOTE_RADIUS_PX` do not vote: the far bird takes the near bird's shift, its cere stays
    out, and the pose is what the near bird alone says (a few mm: one bird's 2 s windows)."""
    rng = np.random.default_rng(11)
    base = _camera()
    cam = Camera(np.array([[1300.0, 0, 640], [0, 1300, 360], [0, 0, 1]]), base.dist, base.rvec, base.tvec, SIZE,
                 "Cam1")  # the near bird's balls 1.3-1.6 px in radius
    X = _birds()
    F, M = X.shape[:2]
    uv, rad = _projections(cam, X)
    rad[:, 8:] = 0.7  # the far bird
    f0, m0 = np.nonzero(rng.random((F, 8)) < 0.85)
    below = np.stack([np.zeros(F), 5.0 + 4.0 * np.arange(F) / F], 1)  # (F, 2) px, the cere under the markers
    f1, m1 = np.nonzero(rng.random((F, 8)) < 0.6)
    m1 = m1 + 8
    px = np.concatenate([uv[f0, m0] + rng.normal(0, 0.3, (f0.size, 2)),
                         uv[f1, m1] + below[f1] + rng.normal(0, 0.3, (f1.size, 2))])
    frames = np.concatenate([f0, f1])
    cands = blobs.Candidates(frames, px, np.full(frames.size, 30.0))
    start = cam.with_pose(cam.rvec + np.radians(0.08) * np.array([0.6, -0.8, 0.0]), cam.tvec + [4.0, -3, 5])
    found, posed = blobs.locate_markers(cands, start, (X, rad), np.arange(M), groups=np.repeat([0, 1], 8))
    err = np.linalg.norm(found.px - cam.project(X[found.frames, found.columns]), axis=1)
    assert np.mean(err > 1.5) < 0.02, np.mean(err > 1.5)
    assert np.sum(found.columns < 8) > 0.45 * f0.size  # those clear of a neighbour
    assert np.linalg.norm(posed.center - cam.center) < 8.0
    assert _angle_deg(posed, cam) < 0.1
