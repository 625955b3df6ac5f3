"""Marker balls integrated over the pixel area (pop3d.synth.marker_pixels) in the synthetic renderer.

One ray per pixel centre (SUB = 1) is the renderer as it was; 4 x 4 rays change a frame only at the balls,
and make a small ball's centre of brightness follow the ball instead of moving in whole-pixel steps.
"""

import numpy as np
import pytest

from pop3d.synth import marker_pixels
from pop3d.synth.mocap import SyncBox
from pop3d.synth.render import CameraRenderer, floor_texture
from pop3d.synth.rig import ARENA, make_rig
from pop3d.synth.scene import MARKER, OPAQUE, MARKER_RADIUS, Primitives

SIZE = (320, 180)


@pytest.fixture(scope="module")
def renderer():
    cam = make_rig(np.random.default_rng(0), SIZE)[0]
    return CameraRenderer(cam, ARENA, SyncBox(), floor_texture(np.random.default_rng(0), 256))


def _world(r, px, depth):
    """World mm seen at distorted-free canvas pixel ``px`` (pinhole), ``depth`` mm in front."""
    ray = np.linalg.solve(r.K, np.array([px[0], px[1], 1.0]))
    return r.cam.R.T @ (ray * depth - r.cam.tvec)


def _balls(centres, body=None):
    """Primitives: one marker ball per row of ``centres`` (N, B, 3) world mm, and an optional opaque body
    ellipsoid (N, 3) behind them."""
    n, b = centres.shape[:2]
    cen, axes, col, kind = [centres], [np.full((b, 3), MARKER_RADIUS)], [np.full((b, 3), 235.0)], [MARKER] * b
    if body is not None:
        cen.append(body[:, None]), axes.append([[60.0, 40.0, 40.0]]), col.append([[90.0, 110.0, 120.0]])
        kind.append(OPAQUE)
    cen = np.concatenate(cen, 1)
    e = cen.shape[1]
    return Primitives(cen, np.broadcast_to(np.eye(3), (n, e, 3, 3)).copy(), np.concatenate(axes).astype(float),
                      np.concatenate(col).astype(float), np.array(kind), np.zeros(e, int))


def _render(r, prims, n, sub, monkeypatch):
    monkeypatch.setattr(marker_pixels, "SUB", sub)
    return r.render(prims, r.prepare(prims), n, 0.0).astype(np.float64).copy()


def test_frames_change_only_at_the_balls(renderer, monkeypatch):
    rng = np.random.default_rng(3)
    px = rng.uniform([40, 40], [SIZE[0] - 40, SIZE[1] - 40], (5, 2)) + renderer.pad
    depth = rng.uniform(1500, 3000, 5)
    centres = np.array([[_world(renderer, p, d) for p, d in zip(px, depth)]])
    body = np.array([_world(renderer, px[0] + 3, depth[0] + 60)])
    prims = _balls(centres, body)
    one = _render(renderer, prims, 0, 1, monkeypatch)
    many = _render(renderer, prims, 0, 4, monkeypatch)
    changed = np.argwhere((one != many).any(-1))[:, ::-1]
    assert changed.shape[0] > 0
    balls = renderer.cam.project(centres[0])
    radius = renderer.cam.K[0, 0] * MARKER_RADIUS / depth
    near = np.linalg.norm(changed[:, None] - balls[None], axis=-1) <= radius + 2.5
    assert near.any(1).all()


def _centroid(img, bg, at):
    d = np.clip((img - bg).min(-1), 0, None)
    y0, x0 = int(at[1]) - 4, int(at[0]) - 4
    w = d[y0:y0 + 9, x0:x0 + 9]
    yy, xx = np.mgrid[y0:y0 + 9, x0:x0 + 9]
    return np.array([(w * xx).sum(), (w * yy).sum()]) / w.sum()


def test_a_small_ball_moves_smoothly(renderer, monkeypatch):
    """A ball about 2 px across moved by 1/10 px steps: its brightness centroid moves in steps with one ray
    per pixel, and nearly by the ball's motion with 4 x 4 rays."""
    depth = renderer.cam.K[0, 0] * MARKER_RADIUS / 1.0  # radius 1 px
    start = np.array([SIZE[0] / 2, SIZE[1] / 2]) + renderer.pad + 0.05
    centres = np.array([[_world(renderer, start + [0.1 * k, 0.07 * k], depth)] for k in range(11)])
    prims = _balls(centres)
    bg = renderer.backgrounds_distorted[0].astype(np.float64)
    truth = renderer.cam.project(centres[:, 0])
    step = {}
    for sub in (1, 4):
        got = np.array([_centroid(_render(renderer, prims, n, sub, monkeypatch), bg, truth[n]) for n in range(11)])
        moved, true_moved = got - got[0], truth - truth[0]
        step[sub] = np.abs(moved - true_moved).max()
    assert step[4] < 0.15 < step[1]
