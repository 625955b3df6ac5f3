"""The 3D-POP layout writer empties the unselected rows in copies of one camera's arrays at a
time (no copy of a whole sequence): the source's arrays stay as they were."""

from __future__ import annotations

import numpy as np

from pop3d.export.demo import write_demo_sequence
from pop3d.export.loading import load_sources
from pop3d.export.run import ExportOptions, run_export
from pop3d.export.select import SelectOptions
from pop3d.io.dataset import read_sequence


def _arrays(seq):
    return [None if a is None else a.copy() for a in (seq.points3d, seq.points2d, seq.points2d_filtered, seq.bbox)]


def test_unselected_rows_empty_and_the_source_untouched(tmp_path):
    write_demo_sequence(tmp_path / "root", n_frames=20, n_birds=2, videos=False)
    src = load_sources(tmp_path / "root", keep_sequence=True)
    before = _arrays(src[0].sequence)
    opt = ExportOptions("3dpop", tmp_path / "out", SelectOptions(every=4, split_by="frame", split_block=4,
                                                                   max_overlap=None), images=None)
    run_export(src, opt, progress=False)
    for a, b in zip(before, _arrays(src[0].sequence)):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a, b)          # NaN where NaN, every value back
    back = read_sequence(next((tmp_path / "out").glob("Pigeon*/Sequence*")))
    kept = np.isfinite(back.points3d).any(axis=(1, 2, 3))
    assert kept.any() and not kept.all() and (np.flatnonzero(kept) % 4 == 0).all()
    np.testing.assert_array_equal(back.points3d[kept], before[0][kept])
