"""fit_poses fits two bodies at a time: the same numbers as one fit per body, problems in bird, body order."""

import numpy as np

from pop3d.mocap import MocapData
from pop3d.pipeline.kabsch import kabsch
from pop3d.pipeline.poses import fit_poses
from pop3d.species import default_species

TMPL = np.array([[0, 0, 0], [23.4, 0, 0], [5, 30, 0], [10, 12, 25.0]]) - [9.6, 10.5, 6.25]


def test_each_body_is_its_own_fit_and_problems_keep_their_order():
    sp = default_species()
    rng = np.random.default_rng(9)
    birds = ["1_0107", "2_0107", "3_0107"]
    labels, cols = [], []
    for b in birds:
        for body in sp.bodies:
            for j, m in enumerate(body.markers):
                if (b, j) == ("2_0107", 3) and body is sp.bodies[0]:
                    continue  # a marker missing from the file: a problem for 2_0107's first body
                labels.append(f"{b}_{m}")
                cols.append(TMPL[j] + rng.normal(0, 0.3, (300, 3)) + rng.normal(0, 500, 3))
    pts = np.stack(cols, 1)
    mocap = MocapData(labels, pts, np.arange(1, 301), 100.0, "test.csv")
    hd = [labels.index(f"3_0107_{m}") for m in sp.bodies[1].markers]
    mocap.points[:, hd] = np.nan  # 3_0107's second body never seen
    templates = {b: {m: TMPL[j] for body in sp.bodies for j, m in enumerate(body.markers)} for b in birds}
    poses = fit_poses(mocap, templates, sp)
    for bi, b in enumerate(birds):
        for k, body in enumerate(sp.bodies):
            one = kabsch(TMPL[:len(body.markers)],
                         mocap.select([f"{b}_{m}" if f"{b}_{m}" in labels else "" for m in body.markers]))
            assert np.array_equal(poses.R[:, bi, k], one.R, equal_nan=True)
            assert np.array_equal(poses.residual[:, bi, k], one.residual, equal_nan=True)
            assert np.array_equal(poses.n_markers[:, bi, k], one.n_used)
    first, second = sp.bodies[0].prefix, sp.bodies[1].prefix
    assert len(poses.problems) == 2
    assert poses.problems[0].startswith(f"2_0107_{first}: markers") and f"3_0107_{second}" in poses.problems[1]
