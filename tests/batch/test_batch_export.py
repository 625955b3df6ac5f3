"""The batch export: per-sequence shards with the splits of the whole root, merged, equal
``pop3d export ROOT`` (run in-process through the batch's own tasks; the cluster run is in
test_batch_cluster.py). Also: gapfill on a too-short sequence is skipped, not failed."""

from __future__ import annotations

import filecmp
import json
from pathlib import Path

import pytest

from pop3d.batch.plan import MERGE_KEY, plan_tasks
from pop3d.batch.tasks import run_task
from pop3d.cli import main
from pop3d.errors import Pop3dError
from pop3d.export.run import ExportOptions
from pop3d.export.select import SelectOptions
from pop3d.export.shards import options_to_dict


@pytest.fixture(scope="module")
def video_root(tmp_path_factory):
    """3 sequences of 2 birds, 1 s, with videos (images are cut)."""
    from pop3d.synth import run_synthesis

    root = tmp_path_factory.mktemp("bexp") / "root"
    for k in (1, 2, 3):
        run_synthesis(root, birds=2, seconds=1.0, seed=k, resolution=(960, 540), video=True, progress=False,
                      sequence=k)
    return root


def _files(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()
                  and not {".shards", ".pop3d-export"} & set(p.parts) and p.name != "manifest.json")


def _batch_export(root, out, fmt, split, every):
    opt = ExportOptions(fmt, out, SelectOptions(split_by=split, every=every))
    tasks = plan_tasks(root, ["export"], {"export": {"options": options_to_dict(opt)}})
    results = {}
    for t in tasks:
        results[t["key"]] = run_task(t, *[results[d] for d in t["deps"]])
    return results


@pytest.mark.parametrize("fmt,split", [("coco", "sequence"), ("yolo-pose", "frame")])
def test_batch_export_equals_export_of_the_root(video_root, tmp_path, fmt, split):
    direct, merged = tmp_path / "direct", tmp_path / "merged"
    assert main(["export", str(video_root), "--format", fmt, "--out", str(direct), "--split", split,
                 "--every", "4"]) == 0
    res = _batch_export(video_root, merged, fmt, split, 4)
    assert [r["status"] for r in res.values()] == ["done"] * 4, res
    assert res[MERGE_KEY]["sequence"] is None and res[MERGE_KEY]["summary"]["shards"] == 3
    names = _files(direct)
    assert names == _files(merged) and any(n.startswith("images/") for n in names)
    assert [n for n in names if not filecmp.cmp(direct / n, merged / n, shallow=False)] == []
    a, b = (json.loads((d / "manifest.json").read_text()) for d in (direct, merged))
    for key in ("counts", "excluded", "leakage", "split_members", "selection", "images", "format"):
        assert a[key] == b[key], key
    assert [s["name"] for s in a["sources"]] == [s["name"] for s in b["sources"]]
    if split == "sequence":
        assert len(a["counts"]) == 3 and not b["leakage"]["leaks"]
    again = _batch_export(video_root, merged, fmt, split, 4)             # resumable: records are current
    assert {r["status"] for r in again.values()} == {"skipped"}
    assert {r["reason"] for r in again.values()} == {"up to date"}
    if fmt == "coco":                          # other options: shards and merge run again, stale images go
        fewer = _batch_export(video_root, merged, fmt, split, 8)
        assert {r["reason"] for r in fewer.values()} == {"parameters changed"}
        listed = {ln.split(",")[0] for ln in (merged / "images.csv").read_text().splitlines()[1:]}
        assert {n for n in _files(merged) if n.startswith("images/")} == listed
        assert 0 < len(listed) < sum(1 for n in names if n.startswith("images/"))


def test_shard_splits_come_from_the_whole_root(video_root, tmp_path):
    """One shard alone gets the split the root assigns its sequence, never its own shares."""
    from pop3d.batch.plan import sequence_folders
    from pop3d.export.shards import export_shard, export_units
    from pop3d.export.split import split_units

    seqs = sequence_folders(video_root)
    units = export_units(seqs)
    assert units["sequences"] == sorted(s.name for s in seqs) and len(units["birds"]) == 6
    fr = {"train": 0.6, "val": 0.3, "test": 0.1}
    want = split_units(units["sequences"], fr, 0)
    opt = ExportOptions("coco", tmp_path / "out", SelectOptions(split_by="sequence", every=10), images=None)
    for seq in seqs:
        summary = export_shard(seq, None, opt, units)
        assert list(summary["counts"]) == [want[seq.name]]
    with pytest.raises(Pop3dError, match="not merged from shards"):
        export_shard(seqs[0], None, ExportOptions("tiff", tmp_path / "o2"), units)


def test_empty_shards_skipped_and_merge_refuses_an_empty_split(video_root, tmp_path):
    from pop3d.batch.plan import sequence_folders
    from pop3d.export.shards import export_units

    bird = export_units(sequence_folders(video_root))["birds"][0]
    opt = ExportOptions("coco", tmp_path / "out", SelectOptions(split_by="sequence", every=10, birds=(bird,)),
                        images=None)
    tasks = plan_tasks(video_root, ["export"], {"export": {"options": options_to_dict(opt)}})
    results = {}
    for t in tasks:
        results[t["key"]] = run_task(t, *[results[d] for d in t["deps"]])
    shards = [r for k, r in results.items() if k != MERGE_KEY]
    assert sorted(r["status"] for r in shards) == ["done", "skipped", "skipped"]
    assert all("nothing of this sequence is exported" in r["reason"] for r in shards if r["status"] == "skipped")
    merge = results[MERGE_KEY]
    assert merge["status"] == "failed" and merge["kind"] == "input" and "cannot be honoured" in merge["error"]
    with pytest.raises(Pop3dError, match="--format and --out"):
        plan_tasks(video_root, ["export"], {})


def test_gapfill_on_a_too_short_sequence_is_skipped(tmp_path):
    from pop3d.synth import run_synthesis

    run_synthesis(tmp_path / "root", birds=1, seconds=0.5, seed=1, resolution=(960, 540), video=False,
                  progress=False, sequence=1)
    (task,) = plan_tasks(tmp_path / "root", ["gapfill"])
    res = run_task(task)
    assert res["status"] == "skipped" and res["error"] is None
    assert "too few" in res["reason"]


def _run_all(tasks):
    results = {}
    for t in tasks:
        results[t["key"]] = run_task(t, *[results[d] for d in t["deps"]])
    return results


def test_broken_sequence_fails_its_shard_and_the_merge_only(video_root, tmp_path):
    import shutil

    root = tmp_path / "root"
    shutil.copytree(video_root, root, ignore=shutil.ignore_patterns("*.mp4"))
    opt = ExportOptions("coco", tmp_path / "out", SelectOptions(split_by="frame", every=10), images=None)
    params = {"export": {"options": options_to_dict(opt)}}
    tasks = plan_tasks(root, ["export"], params)
    broken = next(t for t in tasks if t["step"] == "export")
    for f in (Path(broken["sequence_path"]) / "Annotation").glob("*Keypoint3D*.csv"):
        f.write_text("not,a\nkeypoint,file,at,all\n")
    res = _run_all(tasks)
    assert res[broken["key"]]["status"] == "failed" and res[broken["key"]]["kind"] == "input"
    assert "\n" not in res[broken["key"]]["error"]
    others = [r for k, r in res.items() if k not in (broken["key"], MERGE_KEY)]
    assert [r["status"] for r in others] == ["done", "done"]
    assert res[MERGE_KEY]["status"] == "failed" and res[MERGE_KEY]["blocked_by"] == broken["key"]
    again = _run_all(tasks)                                              # the others are not redone
    assert [again[r["key"]]["reason"] for r in others] == ["up to date", "up to date"]
