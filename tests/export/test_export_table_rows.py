"""Label writers that read the RecordTable's arrays give what the per-record code gives.

``TableInstance`` (an image record's bird, a row of the table) and ``yolo.table_lines``
(YOLO label lines straight from the arrays) exist to save memory on long sequences;
they must not change a byte.
"""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.export.demo import write_demo_sequence
from pop3d.export.loading import load_sources
from pop3d.export.records import CropSettings, Instance, TableInstance, build_table
from pop3d.export.select import SelectOptions, select
from pop3d.export.yolo import table_lines, yolo_lines


@pytest.fixture(scope="module", params=[False, True], ids=["frames", "crops"])
def table(request, tmp_path_factory):
    root = tmp_path_factory.mktemp("rows")
    write_demo_sequence(root, n_frames=16, n_birds=3, videos=False)
    sel = select(load_sources(root), SelectOptions(crop=request.param, max_overlap=None))
    return build_table(sel, CropSettings(margin=0.3, size=96))


def test_table_instances_are_the_rows(table):
    recs = table.records()
    insts = [inst for r in recs for inst in r.instances]
    assert len(insts) == table.inst_image.size > 0
    assert all(isinstance(i, TableInstance) and isinstance(i, Instance) for i in insts)
    for j, inst in enumerate(insts):
        src = table.sources[table.source[table.inst_image[j]]]
        assert inst.bird == src.birds[table.inst_bird[j]] and inst.bird_index == table.inst_bird[j]
        np.testing.assert_array_equal(inst.keypoints, table.keypoints[j])
        np.testing.assert_array_equal(inst.visibility, table.visibility[j])
        np.testing.assert_array_equal(inst.bbox, table.bbox[j])


@pytest.mark.parametrize("pose", [False, True])
def test_yolo_lines_from_the_table(table, pose):
    plain = [Instance(i.bird, i.bird_index, np.array(i.keypoints), np.array(i.visibility), np.array(i.bbox))
             for r in table.records() for i in r.instances]
    recs = table.records()
    k = 0
    for r in recs:                                      # the same records with plain instances
        r.instances, k = plain[k:k + len(r.instances)], k + len(r.instances)
    assert k == len(plain) > len(recs) or table.window[:, 2].min() > 0   # several birds an image, or crops
    for i, rec in enumerate(recs):
        assert table_lines(table, i, pose) == yolo_lines(rec, pose)
