"""`pop3d batch` on a real Dask cluster: a LocalCluster of 2 worker processes, and a
`dask scheduler` + `dask worker` started here, on a synthetic root of 3 sequences."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pop3d.cli import main

pytest.importorskip("distributed")

SEQS = ("Sequence1_n01_07072022", "Sequence2_n01_02072022", "Sequence3_n01_25072022")
REPO = Path(__file__).resolve().parents[2]


def _seq(root: Path, name: str) -> Path:
    return root / "Pigeon01" / name


def _batch(root, *args, capsys):
    capsys.readouterr()
    code = main(["batch", str(root), "--json", "--workers", "2", "--memory-limit", "1.5GB", *args])
    out = json.loads(capsys.readouterr().out)
    return code, {t["key"]: t for t in out["tasks"]}, out


@pytest.fixture(scope="module")
def clicked_root(tmp_path_factory):
    """3 sequences (1 bird, 4 s, no video) with simulated clicks."""
    from pop3d.pipeline.simulate import annotate_sim
    from pop3d.pipeline.steps import open_context
    from pop3d.synth import run_synthesis

    root = tmp_path_factory.mktemp("batch") / "root"
    for k in (1, 2, 3):
        seq, _ = run_synthesis(root, birds=1, seconds=4.0, seed=k, resolution=(960, 540), video=False,
                               progress=False, sequence=k)
        annotate_sim(open_context(seq), 5, 2.0, 0)
    assert sorted(p.name for p in (root / "Pigeon01").iterdir()) == sorted(SEQS)
    return root


@pytest.fixture(scope="module")
def done(clicked_root, tmp_path_factory):
    """The root after one batch of run, qa, gapfill (and the exit code and JSON of it)."""
    root = tmp_path_factory.mktemp("done") / "root"
    shutil.copytree(clicked_root, root)
    code = main(["batch", str(root), "--steps", "run,qa,gapfill", "--json", "--workers", "2",
                 "--time-offset", "none"])
    return root, code


def _copy(src, tmp_path) -> Path:
    dst = tmp_path / "root"
    shutil.copytree(src, dst)
    return dst


def test_all_done_then_rerun_skips(done, tmp_path, capsys):
    root, code = done
    assert code == 0
    for name in SEQS:
        ws = _seq(root, name) / "POP3DAP_Data"
        assert (ws / "Annotation" / f"{name}.propagation.npz").is_file()
        assert (ws / "QA" / "flags.csv").is_file()
        gap = json.loads((ws / "QA" / "gapfill_eval.json").read_text())
        assert gap["sequence"] == name and set(gap["mean_rmse_mm"]) >= {"linear", "spline"}
        assert {p.name for p in (ws / "batch").iterdir()} == {"run.json", "qa.json", "gapfill.json"}
    code, tasks, out = _batch(root, "--steps", "run,qa,gapfill", "--time-offset", "none", capsys=capsys)
    assert code == 0 and out["scheduler"].startswith("LocalCluster (2 worker processes")
    assert "127.0.0.1" in out["scheduler"]
    assert len(tasks) == 9
    assert {t["status"] for t in tasks.values()} == {"skipped"}
    assert {t["reason"] for t in tasks.values()} == {"up to date"}
    assert all(t["camera"] is None and t["error"] is None for t in tasks.values())


def test_broken_sequence_fails_alone_and_others_skip(done, tmp_path, capsys):
    """Seq 2 broken (input error), seq 1 without clicks, seq 3 without predictions."""
    root = _copy(done[0], tmp_path)
    raw = _seq(root, SEQS[1]) / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv"
    raw.write_text("Frame,not,a,tracking,file\n1,2\n")
    data1 = _seq(root, SEQS[0]) / "POP3DAP_Data" / "Data"
    for f in [data1 / f"{SEQS[0]}.annotations.csv", *data1.glob(f"Cam*_{SEQS[0]}.csv")]:
        f.unlink()
    shutil.rmtree(_seq(root, SEQS[2]) / "Predictions")
    code, tasks, _ = _batch(root, "--steps", "run,qa,gapfill", "--time-offset", "none", capsys=capsys)
    assert code == 2                                   # an input error, named per task
    bad = {k: t for k, t in tasks.items() if t["sequence"] == SEQS[1]}
    assert {t["status"] for t in bad.values()} == {"failed"}
    run = bad[f"run:{SEQS[1]}"]
    assert run["kind"] == "input" and "Raw3DTrackingData.csv" in run["error"] and "\n" not in run["error"]
    for step in ("qa", "gapfill"):
        assert bad[f"{step}:{SEQS[1]}"]["error"].startswith(f"not run: run:{SEQS[1]} failed: ")
    assert tasks[f"run:{SEQS[0]}"]["status"] == "skipped"
    assert "no manual clicks" in tasks[f"run:{SEQS[0]}"]["reason"]
    assert tasks[f"qa:{SEQS[2]}"]["status"] == "skipped"
    assert "no predictions for detector QA" in tasks[f"qa:{SEQS[2]}"]["reason"]
    assert tasks[f"gapfill:{SEQS[2]}"]["status"] == "done"           # its inputs changed: it ran again
    assert tasks[f"gapfill:{SEQS[2]}"]["reason"] == "the set of input files changed"
    up_to_date = [k for k, t in tasks.items() if t["reason"] == "up to date"]
    assert sorted(up_to_date) == sorted([f"qa:{SEQS[0]}", f"gapfill:{SEQS[0]}", f"run:{SEQS[2]}"])


def test_killed_batch_resumes(clicked_root, tmp_path, capsys):
    root = _copy(clicked_root, tmp_path)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "pop3d", "batch", str(root), "--steps", "run,qa",
                             "--workers", "2", "--json", "--time-offset", "none"], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    records = [_seq(root, n) / "POP3DAP_Data" / "batch" / "run.json" for n in SEQS]
    try:
        deadline = time.monotonic() + 90
        while not any(r.exists() for r in records) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)            # the batch and its workers, nothing else
        proc.wait()
    finished = [r.exists() for r in records]
    assert any(finished), "no task finished before the kill"
    assert not all(finished), "the batch finished before it could be killed"
    code, tasks, _ = _batch(root, "--steps", "run,qa", "--time-offset", "none", capsys=capsys)
    assert code == 0
    for name, was_done in zip(SEQS, finished):
        assert tasks[f"run:{name}"]["status"] == ("skipped" if was_done else "done")
    assert all(t["status"] in ("done", "skipped") for t in tasks.values())


def _video_sequence(root: Path) -> None:
    from pop3d.video.testvideo import write_test_video

    seq = _seq(root, SEQS[0])
    (seq / "Videos").mkdir(exist_ok=True)
    for c in range(1, 5):
        write_test_video(seq / "Videos" / f"{SEQS[0]}-Cam{c}.mp4", 20, (160, 120), gop=10)


def test_existing_scheduler(done, tmp_path, capsys):
    root = _copy(done[0], tmp_path)
    _video_sequence(root)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    sched_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(sched_file)], env=env, start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        procs.append(subprocess.Popen(dask + ["worker", "--scheduler-file", str(sched_file), "--nworkers", "1",
                                              "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                                              "--local-directory", str(tmp_path / "scratch")],
                                      env=env, start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = json.loads(sched_file.read_text())["address"]
        code, tasks, out = _batch(root, "--steps", "video-index,proxies,run", "--scheduler", address,
                                  "--proxy-width", "80", "--time-offset", "none", capsys=capsys)
    finally:
        for p in procs:
            os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            p.wait(timeout=30)
    assert code == 0 and out["scheduler"].startswith(address)
    vid = {k: t for k, t in tasks.items() if t["step"] in ("video-index", "proxies")}
    assert len(vid) == 24 and {t["camera"] for t in vid.values()} == {"Cam1", "Cam2", "Cam3", "Cam4"}
    for c in range(1, 5):
        assert tasks[f"video-index:{SEQS[0]}:Cam{c}"]["status"] == "done"
        assert tasks[f"video-index:{SEQS[0]}:Cam{c}"]["summary"]["frames"] == 20
        assert tasks[f"proxies:{SEQS[0]}:Cam{c}"]["status"] == "done"
        assert Path(tasks[f"proxies:{SEQS[0]}:Cam{c}"]["summary"]["proxy"]).is_file()
        assert "no video" in tasks[f"video-index:{SEQS[1]}:Cam{c}"]["reason"]
    assert {tasks[f"run:{n}"]["status"] for n in SEQS} == {"skipped"}


def test_export_step_on_the_cluster_equals_export_of_the_root(clicked_root, done, tmp_path, capsys):
    """--steps export: shards (published keypoints), one merge; then all up to date; an empty export exits 4."""
    root = _copy(clicked_root, tmp_path)
    direct, merged = tmp_path / "direct", tmp_path / "merged"
    assert main(["export", str(root), "--format", "coco", "--out", str(direct), "--split", "sequence",
                 "--no-images"]) == 0
    args = ("--steps", "export", "--format", "coco", "--out", str(merged),
            "--export-options=--split sequence --no-images")
    code, tasks, _ = _batch(root, *args, capsys=capsys)
    assert code == 0 and len(tasks) == 4
    assert {t["status"] for t in tasks.values()} == {"done"}
    assert tasks["export-merge"]["sequence"] is None and tasks["export-merge"]["summary"]["shards"] == 3
    for name in ("annotations.json", "annotations_train.json", "annotations_val.json", "annotations_test.json",
                 "images.csv"):
        assert (direct / name).read_bytes() == (merged / name).read_bytes(), name
    a, b = (json.loads((d / "manifest.json").read_text()) for d in (direct, merged))
    assert a["counts"] == b["counts"] and a["leakage"] == b["leakage"] and not b["leakage"]["leaks"]
    assert b["sources"][0]["keypoints"] == a["sources"][0]["keypoints"]
    code, tasks, _ = _batch(root, *args, capsys=capsys)
    assert code == 0 and {t["reason"] for t in tasks.values()} == {"up to date"}
    assert main(["batch", str(root), "--steps", "export", "--format", "coco"]) == 2      # no --out: one line
    assert "--steps export needs --format and --out" in capsys.readouterr().err
    # A root whose templates refuse every keypoint (a refuse level of 1 um): pop3d export exits 4, so does the batch.
    empty = _copy(done[0], tmp_path / "refused")
    code, tasks, _ = _batch(empty, "--steps", "run", "--time-offset", "none", "--max-uncertainty", "0.001",
                            "--good-uncertainty", "0.0005", capsys=capsys)
    runs = [t for t in tasks.values() if t["step"] == "run"]
    assert runs and all(t["status"] == "done" and t["summary"]["placed"] == 0 for t in runs), tasks
    assert main(["export", str(empty), "--format", "coco", "--out", str(tmp_path / "e"), "--no-images"]) == 4
    code, tasks, _ = _batch(empty, "--steps", "export", "--format", "coco", "--out", str(tmp_path / "e2"),
                            "--export-options=--no-images", capsys=capsys)
    assert code == 4 and tasks["export-merge"]["kind"] == "empty"
    assert {t["status"] for k, t in tasks.items() if k != "export-merge"} == {"skipped"}
