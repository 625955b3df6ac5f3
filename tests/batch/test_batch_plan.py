"""The batch plan, resumption records, task status records and exit codes (no cluster)."""

from __future__ import annotations

import json
import shutil

import pytest

from pop3d._version import __version__
from pop3d.batch.plan import parse_steps, plan_tasks, task_key
from pop3d.batch.records import (fingerprints, forget_record, read_record, record_path, stale_reason,
                                 write_record)
from pop3d.batch.runner import batch_exit_code
from pop3d.batch.tasks import run_task
from pop3d.errors import Pop3dError


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """2 sequences (1 bird, 2 s, no video), no clicks."""
    from pop3d.synth import run_synthesis

    root = tmp_path_factory.mktemp("plan") / "root"
    for k in (1, 2):
        run_synthesis(root, birds=1, seconds=2.0, seed=k, resolution=(960, 540), video=False, progress=False,
                      sequence=k)
    return root


def test_parse_steps_orders_and_refuses_unknown():
    assert parse_steps("qa,run") == ["run", "qa"]
    assert parse_steps(" proxies , video-index ") == ["video-index", "proxies"]
    with pytest.raises(Pop3dError, match="unknown step.*detect"):
        parse_steps("run,detect")
    with pytest.raises(Pop3dError, match="none given"):
        parse_steps(",")


def test_plan_has_camera_tasks_and_dependencies(root):
    tasks = plan_tasks(root, parse_steps("video-index,proxies,run,qa"), {"qa": {"predictions": "P"}})
    keys = [t["key"] for t in tasks]
    assert len(tasks) == 2 * (4 + 4 + 1 + 1) and len(set(keys)) == len(keys)
    by = {t["key"]: t for t in tasks}
    seq = tasks[0]["sequence"]
    assert by[task_key("proxies", seq, "Cam3")]["deps"] == [task_key("video-index", seq, "Cam3")]
    assert by[task_key("proxies", seq, "Cam3")]["video"].endswith(f"Videos/{seq}-Cam3.mp4")
    assert by[task_key("qa", seq)]["deps"] == [task_key("run", seq)]
    assert by[task_key("qa", seq)]["params"] == {"predictions": "P"} and by[task_key("run", seq)]["camera"] is None
    for t in tasks:                                    # prerequisites come first
        assert all(keys.index(d) < keys.index(t["key"]) for d in t["deps"])
    only_qa = plan_tasks(root, ["qa"])                 # run not in the batch: no dependency
    assert [t["deps"] for t in only_qa] == [[], []]
    json.dumps(tasks)                                  # plain data only


def test_plan_refuses_a_missing_root(tmp_path):
    with pytest.raises(Pop3dError, match="no such folder"):
        plan_tasks(tmp_path / "nope", ["run"])


def _inputs(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("1\n")
    b.write_text("2\n")
    return [a, b]


def test_record_current_until_something_changes(tmp_path):
    files = _inputs(tmp_path)
    out = tmp_path / "ws" / "out.npz"
    out.parent.mkdir()
    out.write_bytes(b"x")
    fps = fingerprints(files, tmp_path)
    assert [d["path"] for d in fps] == ["a.csv", "b.csv"]
    path = write_record(tmp_path / "ws", "run", None, {"k": 1}, fps, [out], tmp_path, {"n": 3})
    assert path == record_path(tmp_path / "ws", "run") and path.name == "run.json"
    rec = read_record(path)
    assert rec["pop3d"] == __version__ and rec["outputs"] == ["ws/out.npz"]
    assert stale_reason(rec, {"k": 1}, fingerprints(files, tmp_path), tmp_path) is None
    assert stale_reason(rec, {"k": 2}, fps, tmp_path) == "parameters changed"
    assert stale_reason({**rec, "pop3d": "0.0.1"}, {"k": 1}, fps, tmp_path).startswith("made by pop3d 0.0.1")
    assert stale_reason(rec, {"k": 1}, fingerprints(files[:1], tmp_path), tmp_path) == \
        "the set of input files changed"
    files[1].write_text("3\n")
    assert stale_reason(rec, {"k": 1}, fingerprints(files, tmp_path), tmp_path) == "input changed: b.csv"
    files[1].write_text("2\n")
    out.unlink()
    assert stale_reason(rec, {"k": 1}, fingerprints(files, tmp_path), tmp_path) == "output missing: ws/out.npz"
    assert stale_reason(None, {}, [], tmp_path) == "no record of a finished run"
    forget_record(tmp_path / "ws", "run")
    assert not path.exists()


def test_records_survive_a_moved_root(tmp_path):
    src = tmp_path / "one"
    src.mkdir()
    files = _inputs(src)
    write_record(src / "ws", "qa", None, {}, fingerprints(files, src), files, src)
    dst = tmp_path / "two"
    shutil.copytree(src, dst)
    rec = read_record(record_path(dst / "ws", "qa"))
    assert stale_reason(rec, {}, fingerprints([dst / "a.csv", dst / "b.csv"], dst), dst) is None


def test_unreadable_record_means_run_again(tmp_path):
    p = tmp_path / "batch" / "run.json"
    p.parent.mkdir()
    p.write_text("{not json")
    assert read_record(p) is None


def test_run_task_not_ready_failed_and_dependency(root):
    tasks = {t["key"]: t for t in plan_tasks(root, ["video-index", "run", "qa"])}
    seq = next(iter(tasks.values()))["sequence"]
    res = run_task(tasks[task_key("run", seq)])
    assert res["status"] == "skipped" and "no manual clicks" in res["reason"] and res["error"] is None
    res = run_task(tasks[task_key("video-index", seq, "Cam1")])
    assert res["status"] == "skipped" and res["reason"] == f"no video Videos/{seq}-Cam1.mp4"
    no_pred = {**tasks[task_key("qa", seq)], "params": {"predictions": "NoSuchFolder"}}
    res = run_task(no_pred)
    assert res["status"] == "skipped" and "no predictions for detector QA" in res["reason"]
    failed = {"key": "run:x", "status": "failed", "error": "x.csv: line 3: bad", "kind": "input"}
    res = run_task(tasks[task_key("qa", seq)], failed)
    assert res["status"] == "failed" and res["kind"] == "dependency" and res["blocked_by"] == "run:x"
    assert res["error"] == "not run: run:x failed: x.csv: line 3: bad"
    json.dumps(res)


def test_run_task_classifies_a_bad_input(root, tmp_path):
    seq_dir = next((root / "Pigeon01").iterdir())
    copy = tmp_path / seq_dir.name
    shutil.copytree(seq_dir, copy)
    for f in (copy / "CalibrationInfo").glob("*Intrinsics.p"):
        f.write_bytes(b"not a pickle")
    task = {**plan_tasks(copy, ["qa"])[0], "sequence_path": str(copy)}
    res = run_task(task)
    assert res["status"] == "failed" and res["kind"] == "input", res
    assert "Intrinsics.p" in res["error"] and "\n" not in res["error"]


def test_exit_code_worst_cause_first():
    ok = {"status": "done"}
    assert batch_exit_code([ok, {"status": "skipped"}]) == 0
    assert batch_exit_code([ok, {"status": "failed", "kind": "input"}]) == 2
    assert batch_exit_code([{"status": "failed", "kind": "empty"}, {"status": "failed", "kind": "input"}]) == 2
    assert batch_exit_code([{"status": "failed", "kind": "input"}, {"status": "failed", "kind": "bug"}]) == 1
    assert batch_exit_code([{"status": "failed", "kind": "dependency", "cause": "environment"},
                            {"status": "failed", "kind": "input"}]) == 3


def test_dask_is_imported_only_when_a_batch_starts():
    import subprocess
    import sys

    code = ("import sys, pop3d.cli, pop3d.batch.plan, pop3d.batch.tasks, pop3d.batch.runner\n"
            "pop3d.cli.build_parser()\n"
            "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "[]"
