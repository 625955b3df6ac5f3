"""Export from a workspace's propagation reads no published values, in either bird order."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import pop3d
from pop3d.export.demo import write_demo_sequence
from pop3d.export.loading import load_source
from pop3d.pipeline.outputs import write_propagation_npz
from pop3d.pipeline.propagate import Propagation


@pytest.fixture()
def seq_dir(tmp_path):
    return write_demo_sequence(tmp_path / "ds", n_frames=12, n_birds=3, videos=False)


def _write_propagation(seq_dir, order):
    seq = pop3d.read_sequence(seq_dir)
    p2 = seq.points2d.copy()
    p2[..., 0] += 1.25
    o = list(order)
    prop = Propagation([seq.birds[i] for i in o], list(seq.point_names), np.arange(seq.n_frames),
                       seq.points3d[:, o], p2[:, :, o], ~np.isnan(p2[:, :, o, :, 0]), seq.bbox[:, :, o])
    write_propagation_npz(seq_dir / "POP3DAP_Data" / "Annotation" / f"{seq.name}.propagation.npz",
                          prop, seq.camera_names)
    return seq


def _arrays(src):
    return {k: getattr(src, k) for k in ("points2d", "points3d", "visibility", "partial", "gap")}


def test_bird_order_and_published_values_do_not_matter(seq_dir):
    seq = _write_propagation(seq_dir, [2, 0, 1])          # the general (copying) path
    reordered = _arrays(load_source(seq_dir, keep_sequence=False))
    _write_propagation(seq_dir, [0, 1, 2])                # already in order: no copy
    direct = load_source(seq_dir, keep_sequence=False)
    assert direct.keypoint_source == "propagated" and direct.sequence is None
    for k, v in _arrays(direct).items():
        np.testing.assert_array_equal(v, reordered[k], err_msg=k)
    kp = seq.points2d[:, :, :, seq.species.keypoint_point_index]
    ok = direct.visibility > 0
    np.testing.assert_allclose(direct.points2d[ok][:, 0] - kp[ok][:, 0], 1.25, atol=1e-9)
    # published 2D values replaced (same rows): superseded, never read into the export
    for f in (seq_dir / "Annotation").glob("*-Keypoint2D.csv"):
        df = pd.read_csv(f)
        cols = [c for c in df.columns if c.endswith("_x")]
        df[cols] = 7.0
        df.to_csv(f, index=False)
    again = load_source(seq_dir, keep_sequence=False)
    for k, v in _arrays(again).items():
        np.testing.assert_array_equal(v, _arrays(direct)[k], err_msg=k)
    kept = load_source(seq_dir)                          # the 3D-POP layout keeps the sequence
    assert kept.sequence is not None
    np.testing.assert_allclose(kept.sequence.points2d[..., 0], seq.points2d[..., 0] + 1.25, atol=1e-9)
