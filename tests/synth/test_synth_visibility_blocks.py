"""``--no-video`` visibility from the ellipsoids of a block of frames at a time equals the
visibility from every frame's ellipsoids at once (what rendering sessions use)."""

from __future__ import annotations

import numpy as np

from pop3d.species import default_species
from pop3d.synth import _STREAMS, _date
from pop3d.synth.scene import bird_primitives, neck_lengths, session_visibility, visibility
from pop3d.synth.session import simulate


def test_block_visibility_is_the_whole_series_visibility():
    sp = default_species()
    rngs = dict(zip(_STREAMS, (np.random.default_rng(s) for s in np.random.SeedSequence(4).spawn(len(_STREAMS)))))
    s = simulate(sp, 3, 3.0, (960, 540), 0.03, np.full(3, 0.3), 3.0, rngs, _date(rngs["birds"]), 1, keep_prims=True)
    whole = np.stack([visibility(s.prims, cam, s.truth.points3d) for cam in s.cams])
    assert 0.2 < whole.mean() < 1.0                              # some points hidden, most seen
    for block in (7, 1800):                                      # blocks that do not divide the length, one block
        blocks = session_visibility(sp, s.templates, s.roles, s.poses_video, s.cams, s.truth.points3d, block=block)
        np.testing.assert_array_equal(blocks, whole)
    part = bird_primitives(sp, s.templates, s.roles, tuple(a[10:17] for a in s.poses_video),
                           neck=neck_lengths(s.templates, s.roles, s.poses_video))
    np.testing.assert_array_equal(part.axes, s.prims.axes)       # the neck's length of the whole series
    np.testing.assert_array_equal(part.center, s.prims.center[10:17])
