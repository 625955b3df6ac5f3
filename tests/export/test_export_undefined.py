"""A keypoint that was never defined (template refused) is absent, not a gap in every frame."""

import numpy as np

from pop3d.export.source import build_source
from pop3d.species import default_species


def test_undefined_keypoint_is_not_a_gap():
    sp = default_species()
    F, B, K = 5, 2, len(sp.keypoint_names)
    rng = np.random.default_rng(0)
    p3 = rng.normal(0, 50, (F, B, K, 3)) + [0, 0, 150]
    p2 = rng.uniform(10, 300, (1, F, B, K, 2))
    p3[:, 0, sp.keypoint_names.index("bp_bottomKeel")] = np.nan  # never placed for bird 0
    p3[2, 1, 0] = np.nan  # a real gap: bird 1 lost its beak in frame 2
    src = build_source("s", sp, ["a", "b"], ["Cam1"], np.array([[320, 320]]), p2, p3)
    assert not src.gap[:, 0].any()
    assert list(src.gap[:, 1]) == [False, False, True, False, False]
