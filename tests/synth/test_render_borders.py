"""Synthetic renderer at the canvas and image borders: birds half outside, at a corner, far outside.

Regression: ``pop3d synth DS --birds 3 --seconds 10 --seed 3 --resolution 960x540``
crashed with "zero-size array to reduction operation minimum" in the ROI re-distortion
when a bird touched the pinhole canvas's left or top edge (a negative slice start).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pop3d.geometry import rodrigues_to_matrix
from pop3d.species import default_species
from pop3d.synth.birds import body_roles, make_bird_ids, make_templates
from pop3d.synth.mocap import SyncBox
from pop3d.synth.render import CameraRenderer, floor_texture
from pop3d.synth.rig import ARENA, make_rig
from pop3d.synth.scene import bird_primitives

SIZES = [(96, 54), (160, 90), (250, 144)]
_renderers: dict = {}


def _renderer(size, rig_seed):
    key = (size, rig_seed)
    if key not in _renderers:
        cam = make_rig(np.random.default_rng(rig_seed), size)[3 * rig_seed]  # two different cameras
        _renderers[key] = CameraRenderer(cam, ARENA, SyncBox(), floor_texture(np.random.default_rng(0), 256))
    return _renderers[key]


def _world_at_pixel(r, px, depth):
    """World point (mm) seen at padded-canvas pixel ``px`` (pinhole), ``depth`` mm in front."""
    K, cam = r.K, r.cam
    ray = np.linalg.solve(K, np.array([px[0], px[1], 1.0]))
    return cam.R.T @ (ray * depth - cam.tvec)


def _scene(r, seed, n_birds):
    """Primitives of ``n_birds`` birds whose trunks project on or beyond the canvas borders."""
    rng = np.random.default_rng(seed)
    sp = default_species()
    roles = body_roles(sp)
    templates = make_templates(sp, make_bird_ids(n_birds, "01072022", rng), rng)
    wp, hp = r.size_p
    edge_x = [-40.0, -3.0, 0.0, 1.0, wp - 1.0, wp + 0.5, wp + 30.0]
    edge_y = [-40.0, -3.0, 0.0, 1.0, hp - 1.0, hp + 0.5, hp + 30.0]
    R = rodrigues_to_matrix(rng.normal(0, 1.0, (1, n_birds, 2, 3)))
    t = np.empty((1, n_birds, 2, 3))
    for b in range(n_birds):
        if rng.random() < 0.5:
            px = (rng.choice(edge_x), rng.uniform(-40, hp + 30))
        else:
            px = (rng.uniform(-40, wp + 30), rng.choice(edge_y))
        t[0, b, 0] = _world_at_pixel(r, px, rng.uniform(400.0, 6000.0))
        t[0, b, 1] = t[0, b, 0] + R[0, b, 0] @ np.array([60.0, 0.0, 40.0])
    return bird_primitives(sp, templates, roles, (R, t))


@settings(max_examples=40, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 10_000), size=st.sampled_from(SIZES), n_birds=st.integers(1, 4),
       rig_seed=st.integers(0, 1), led=st.booleans())
def test_birds_at_the_borders_render(seed, size, n_birds, rig_seed, led):
    r = _renderer(size, rig_seed)
    prims = _scene(r, seed, n_birds)
    prep = r.prepare(prims)
    img = r.render(prims, prep, 0, led)
    assert img.shape == (size[1], size[0], 3) and img.dtype == np.uint8
    for v0, v1, u0, u1 in r._dirty:
        assert 0 <= v0 < v1 <= size[1] and 0 <= u0 < u1 <= size[0]


@pytest.mark.parametrize("size", SIZES)
def test_roi_at_each_canvas_corner(size):
    r = _renderer(size, 0)
    wp, hp = r.size_p
    out = r.backgrounds_distorted[0].copy()
    canvas = r._work[0]
    for xs, ys in ((np.array([0, 1]), np.array([0, 1])), (np.array([wp - 1]), np.array([hp - 1])),
                   (np.array([0, wp - 1]), np.array([hp - 2, hp - 1])), (np.array([], int), np.array([], int))):
        r._dirty = []
        r._remap_roi(out, canvas, xs, ys)
        for v0, v1, u0, u1 in r._dirty:
            assert 0 <= v0 < v1 <= size[1] and 0 <= u0 < u1 <= size[0]
