"""Batch export (per-sequence shards + merge) of DeepLabCut, 3dpop, N6000 and lift3d equals
``pop3d export ROOT --format F``, file by file (text byte for byte, H5 and npz value for value).

The root has sequences with different birds (2, 1 and 2), so the DeepLabCut individuals are
slots ``bird1..bird2`` over the whole export, which no shard alone can know (its tables are
rebuilt by the merge), and one shard is single-animal. COCO / YOLO: ``test_batch_export.py``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from pop3d.batch.plan import MERGE_KEY, plan_tasks
from pop3d.batch.tasks import run_task
from pop3d.cli import main
from pop3d.export.run import ExportOptions
from pop3d.export.select import SelectOptions
from pop3d.export.shards import options_to_dict

SKIP = {".shards", ".pop3d-export"}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """3 sequences of 2, 1 and 2 birds, 1 s, 640x360 videos."""
    from pop3d.synth import run_synthesis

    r = tmp_path_factory.mktemp("bfmt") / "root"
    for k, birds in ((1, 2), (2, 1), (3, 2)):
        run_synthesis(r, birds=birds, seconds=1.0, seed=10 + k, resolution=(640, 360), video=True,
                      progress=False, sequence=k)
    return r


def _files(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*") if (p.is_file() or p.is_symlink())
                  and not SKIP & set(p.parts) and p.name not in ("manifest.json", ".pop3d.lock"))


def _batch(root, out, fmt, split, every):
    opt = ExportOptions(fmt, out, SelectOptions(split_by=split, every=every))
    results = {}
    for t in plan_tasks(root, ["export"], {"export": {"options": options_to_dict(opt)}}):
        results[t["key"]] = run_task(t, *[results[d] for d in t["deps"]])
    return results


def _same_file(a: Path, b: Path, direct: Path, merged: Path) -> bool:
    if a.is_symlink() or b.is_symlink():
        return os.readlink(a) == os.readlink(b)
    if a.suffix == ".h5":
        from pop3d.export.dlc import read_dlc_labels

        x, y = read_dlc_labels(a), read_dlc_labels(b)
        return x.index.equals(y.index) and x.columns.equals(y.columns) and \
            np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True)
    if a.suffix == ".npz":
        with np.load(a) as x, np.load(b) as y:
            return x.files == y.files and all(np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind == "f")
                                              for k in x.files)
    ta, tb = a.read_bytes(), b.read_bytes()
    if a.name == "config.yaml":                            # DeepLabCut's project_path is the folder
        ta = ta.replace(str(direct.resolve()).encode(), b"OUT")
        tb = tb.replace(str(merged.resolve()).encode(), b"OUT")
    return ta == tb


@pytest.mark.parametrize("fmt,split", [("dlc", "sequence"), ("n6000", "sequence"), ("lift3d", "frame"),
                                       ("3dpop", "sequence")])
def test_batch_export_equals_export_of_the_root(root, tmp_path, fmt, split):
    direct, merged = tmp_path / "direct", tmp_path / "merged"
    assert main(["export", str(root), "--format", fmt, "--out", str(direct), "--split", split,
                 "--every", "4"]) == 0
    res = _batch(root, merged, fmt, split, 4)
    assert [r["status"] for r in res.values()] == ["done"] * 4, res
    assert res[MERGE_KEY]["summary"]["shards"] == 3
    names = _files(direct)
    assert names == _files(merged) and len(names) > 5
    assert [n for n in names if not _same_file(direct / n, merged / n, direct, merged)] == []
    a, b = (json.loads((d / "manifest.json").read_text()) for d in (direct, merged))
    for key in ("counts", "excluded", "leakage", "split_members", "selection", "images", "format"):
        assert a[key] == b[key], key
    again = _batch(root, merged, fmt, split, 4)                          # resumable
    assert {r["reason"] for r in again.values()} == {"up to date"}


def test_dlc_merge_gives_every_sequence_its_slots(root, tmp_path):
    """Shards hold the birds' own IDs; the merged project has slots, with the numbers in them."""
    import yaml

    from pop3d.export.dlc import read_dlc_labels

    out = tmp_path / "m"
    res = _batch(root, out, "dlc", None, 5)
    assert {r["status"] for r in res.values()} == {"done"}, res
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["multianimalproject"] and cfg["individuals"] == ["bird1", "bird2"] and cfg["identity"] is False
    slots = json.loads((out / "splits.json").read_text())["individual_slots"]
    assert len(slots) == 3 and sorted(len(v) for v in slots.values()) == [1, 2, 2]
    for seq, birds in slots.items():
        shard = out / ".shards" / seq / "labeled-data" / f"{seq}-Cam1" / "CollectedData_pop3d.h5"
        mine, whole = read_dlc_labels(shard), read_dlc_labels(out / "labeled-data" / f"{seq}-Cam1" /
                                                             "CollectedData_pop3d.h5")
        assert mine.index.equals(whole.index)
        bird_of = {slot: bird for bird, slot in birds.items()}
        for c in whole.columns:                                          # (scorer, slot, part, coord)
            if c[1] not in bird_of:                                      # a slot this sequence leaves empty
                assert whole[c].isna().all()
                continue
            mc = (c[0], bird_of[c[1]], c[2], c[3]) if mine.columns.nlevels == 4 else (c[0], c[2], c[3])
            np.testing.assert_array_equal(whole[c].to_numpy(), mine[mc].to_numpy())
        assert np.isfinite(whole.to_numpy()).any()
