"""Fuzz every importer of pop3d with mutated valid files; print what each case gave.

For each importer a small valid file is written, then ``--cases`` mutations of it
(byte flips, truncation, inserted bytes, unicode junk, huge or odd numbers, repeated or
dropped lines; :mod:`pop3d.fuzzing`) are read back in a worker process. Each case ends as

* ``valid``: the reader returned data,
* ``clear``: a one-line :class:`pop3d.errors.Pop3dError` (what the README promises),
* ``traceback``: any other exception (a bug),
* ``hang``: no answer within ``--timeout`` seconds,
* ``crash``: the worker died (segfault, abort); the next cases run in a new worker.

The cases are deterministic (case k of importer I is drawn from ``Random("I:k")``).
Workers run with a memory limit (``--memory-gib``) so an absurd allocation is a
``MemoryError`` traceback, not a swapping machine.

Usage::

    python benchmarks/fuzz_importers.py                  # 400 cases per importer
    python benchmarks/fuzz_importers.py --cases 100 --only table,n6000 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))


# ----- seeds: one small valid file per importer ------------------------------------------
def _mocap(labels, first=1, seed=0):
    import numpy as np

    from pop3d.mocap import MocapData

    rng = np.random.default_rng(seed)
    return MocapData(labels, rng.normal(0, 100, (6, len(labels), 3)) + [0, 0, 200],
                     np.arange(first, first + 6))


def _dlc_frame():
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(1)
    cols = pd.MultiIndex.from_tuples([("DLC", b, k, c) for b in ("452_0107", "54_0107")
                                      for k in ("hd_beak", "bp_tail") for c in ("x", "y", "likelihood")],
                                     names=["scorer", "individuals", "bodyparts", "coords"])
    return pd.DataFrame(rng.uniform(0, 500, (5, len(cols))), columns=cols)


def write_seeds(d: Path) -> dict[str, str]:
    """Write the seed files into ``d``; returns importer name -> seed file (relative)."""
    import pop3d
    from pop3d.synth.builder import small_sequence
    from pop3d._paths import resource_path
    from pop3d.mocap.c3d import write_c3d
    from pop3d.calib.formats import write_anipose_toml, write_label3d_mat, write_opencv_yaml
    from pop3d.mocap.vicon import write_vicon_csv
    from pop3d.io import pipeline_files as pf
    from pop3d.io.calibration import write_camera_pickles

    seq = small_sequence(n_frames=4)
    seq_dir = pop3d.write_sequence(seq, d / "root")
    t = seq_dir.name
    cams = seq.cameras[:2]
    shutil.copy(resource_path("species", "pigeon.toml"), d / "species.toml")
    (d / "Pop3DMetadata.csv").write_text(
        "Sequence,ViconTrial,SonyVideoName,IndividualNum,Date,Subjects\n"
        "1,Trial1,C0001,2,01072022,452_0107;54_0107\n3,Trial3,C0003,1,02072022,47_2806\n")
    shutil.copy(seq_dir / "Annotation" / f"{t}-Cam1-BBox.csv", d / "table.csv")
    pf.write_raw_tracking(d / "Raw3DTrackingData.csv", _mocap(["452_0107_hd1", "452_0107_hd2"], 101))
    write_vicon_csv(d / "vicon.csv", _mocap(["452_0107:hd1", "452_0107:hd2"]), extra_sections=True)
    pf.write_marker_template(d / "452_0107.mp", "452_0107", {"hd1": [1.5, -2, 3], "hd2": [0, 1, 2]})
    pf.write_custom_features(d / "452_0107.customFeatures.txt", "452_0107", {"hd_beak": [10, 0.5, -3]})
    (d / "n6000.json").write_text(json.dumps({"info": {"Keypoints": ["hd_beak", "bp_tail"]}, "Annotations": [
        {"Image-ID": 0, "BirdID": ["452_0107"],
         "Keypoint3D": {"452_0107": {"hd_beak": [517.1, 3122.5, 169.7], "bp_tail": [1, 2, 3]}},
         "CameraData": [{"CamName": "Cam1", "Path": "Train/Cam1/S-F1.jpg",
                         "BBox": {"452_0107": [2807.5, 71.7, 2972.2, 271.0]},
                         "Keypoint2D": {"452_0107": {"hd_beak": [2912.2, 166.1]}}}]}]}))
    write_camera_pickles(cams[0], d / "T-Cam1-Intrinsics.p", d / "T-Cam1-Extrinsics.p")
    write_c3d(d / "trial.c3d", _mocap(["452_0107:hd1", "452_0107:hd2"]))
    write_anipose_toml(d / "calibration.toml", cams)
    write_opencv_yaml(d / "calibration.yaml", cams)
    write_label3d_mat(d / "calibration.mat", cams)
    df = _dlc_frame()
    df.to_csv(d / "T-Cam1-DLC.csv")
    df.to_hdf(d / "T-Cam1-DLC.h5", key="df_with_missing")
    from pop3d.video.testvideo import write_test_video

    write_test_video(d / "video.mp4", 8, (64, 48), gop=4)
    return {
        "species": "species.toml", "metadata": "Pop3DMetadata.csv", "table": "table.csv",
        "sequence": f"root/{seq_dir.relative_to(d / 'root')}/Annotation/{t}-Cam1-Keypoint2D.csv",
        "raw-tracking": "Raw3DTrackingData.csv", "vicon-csv": "vicon.csv",
        "marker-template": "452_0107.mp", "custom-features": "452_0107.customFeatures.txt",
        "n6000": "n6000.json", "pickle": "T-Cam1-Intrinsics.p", "c3d": "trial.c3d",
        "anipose-toml": "calibration.toml", "opencv-yaml": "calibration.yaml",
        "label3d-mat": "calibration.mat", "dlc-csv": "T-Cam1-DLC.csv", "dlc-h5": "T-Cam1-DLC.h5",
        "video": "video.mp4",
    }


def _reader(name: str):
    """The public reader of an importer: a function of the mutated file's path."""
    import pop3d
    from pop3d.calib import formats
    from pop3d.io import pipeline_files as pf

    if name == "sequence":
        return lambda p: pop3d.read_sequence(p.parent.parent)
    if name == "pickle":
        from pop3d.io.calibration import read_intrinsics
        from pop3d.pickles import load_pickle

        return lambda p: (load_pickle(p), read_intrinsics(p))
    if name == "video":
        from pop3d.video.index import build_index
        from pop3d.video.reader import VideoReader

        def read_video(p):
            index = build_index(p)
            reader = VideoReader(p, index=index, use_cache=False)
            reader.read(index.n_frames - 1)
        return read_video
    from pop3d.mocap.c3d import read_c3d
    from pop3d.mocap.vicon import read_vicon_csv
    from pop3d.io.csvtable import read_table
    from pop3d.io.metadata import read_metadata
    from pop3d.qa.predictions import read_dlc_csv, read_dlc_h5
    from pop3d.species import read_species

    return {"species": read_species, "metadata": read_metadata, "table": read_table,
            "raw-tracking": pf.read_raw_tracking, "vicon-csv": read_vicon_csv,
            "marker-template": pf.read_marker_template, "custom-features": pf.read_custom_features,
            "n6000": pop3d.read_n6000, "c3d": read_c3d, "anipose-toml": formats.read_anipose_toml,
            "opencv-yaml": formats.read_opencv_yaml, "label3d-mat": formats.read_label3d_mat,
            "dlc-csv": read_dlc_csv, "dlc-h5": read_dlc_h5}[name]


# ----- worker: run cases start..stop-1 of one importer, one line per case -------------------
def worker(name: str, seed_dir: Path, rel: str, start: int, stop: int, timeout: int, memory_gib: float,
           first: int = 0):
    import resource
    import signal

    from pop3d.errors import Pop3dError
    from pop3d.fuzzing import mutate, random_mutations

    limit = int(memory_gib * (1 << 30))
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    work = Path(tempfile.mkdtemp(prefix=f"work-{name}-", dir=seed_dir))  # removed with the seeds
    os.environ["POP3D_CACHE_DIR"] = str(work / "cache")
    read = _reader(name)
    if name == "sequence":
        shutil.copytree(seed_dir / "root", work / "root")
        target = work / rel
    else:
        target = work / Path(rel).name
    original = (seed_dir / rel).read_bytes()

    def alarm(*_):
        raise TimeoutError("case took too long")

    signal.signal(signal.SIGALRM, alarm)
    for k in ([-1] if start < 0 else []) + list(range(max(start, first), stop)):
        ops = random_mutations(random.Random(f"{name}:{k}"))
        target.write_bytes(mutate(original, ops) if k >= 0 else original)
        signal.alarm(timeout)
        try:
            read(target)
            status, detail = "valid", ""
        except Pop3dError as exc:
            status, detail = ("clear" if "\n" not in str(exc).strip() else "multiline"), ""
        except TimeoutError:
            status, detail = "hang", ""
        except Exception as exc:  # noqa: BLE001 - the point: any other exception is a bug
            status, detail = "traceback", f"{type(exc).__name__}: {' '.join(str(exc).split())[:120]}"
        finally:
            signal.alarm(0)
        print(json.dumps([k, status, detail]), flush=True)
    shutil.rmtree(work, ignore_errors=True)


# ----- parent: restart workers after crashes, count ----------------------------------------
def _watch(cmd, silence_s: float):
    """Run a worker; kill it when it prints nothing for ``silence_s`` (a hang inside C code,
    where the worker's own alarm cannot fire). Returns (stdout lines, exit code or "hang", stderr)."""
    err = tempfile.TemporaryFile("w+")  # a pipe could fill up and stall a chatty worker
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, cwd=REPO)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    seen, quiet_since = 0, time.monotonic()
    while proc.poll() is None:
        time.sleep(0.5)
        if len(lines) != seen:
            seen, quiet_since = len(lines), time.monotonic()
        elif time.monotonic() - quiet_since > silence_s:
            proc.kill()
            proc.wait()
            reader.join(5)
            return lines, "hang", ""
    reader.join(10)
    err.seek(0)
    return lines, proc.returncode, err.read()[-2000:]


def run_importer(name, seed_dir, rel, cases, timeout, memory_gib, first: int = 0) -> dict:
    counts, kinds, crashes = Counter(), Counter(), []
    k = -1  # case -1 is the seed itself: it must be valid
    seed_status = None
    t0 = time.perf_counter()
    while k < cases:
        cmd = [sys.executable, __file__, "--worker", name, "--seed-dir", str(seed_dir), "--rel", rel,
               "--start", str(k), "--stop", str(cases), "--timeout", str(timeout),
               "--memory-gib", str(memory_gib), "--first", str(first)]
        lines, returncode, stderr = _watch(cmd, timeout + 30)
        last = k - 1
        for line in lines:
            try:
                idx, status, detail = json.loads(line)
            except ValueError:
                continue
            last = idx
            if idx < 0:
                seed_status = status if status != "traceback" else detail
                continue
            counts[status] += 1
            if detail:
                kinds[re.sub(r"\d+", "#", detail)[:80]] += 1
        if last >= cases - 1:
            break
        crash_at = -1 if last < -1 else (first if last == -1 else last + 1)
        if crash_at >= 0:
            counts["hang" if returncode == "hang" else "crash"] += 1
            crashes.append((crash_at, returncode))
        else:
            seed_status = f"worker died ({returncode}): {stderr.strip()[-200:]}"
        k = max(crash_at + 1, first)
    return {"importer": name, "cases": cases - first, "seed": seed_status, "counts": dict(counts),
            "kinds": kinds.most_common(3), "crashes": crashes[:5], "s": time.perf_counter() - t0}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", type=int, default=400, help="cases per importer (default 400)")
    p.add_argument("--first", type=int, default=0,
                   help="first case to run (to reproduce one: --first K --cases K+1)")
    p.add_argument("--only", help="comma-separated importers (default: all)")
    p.add_argument("--jobs", type=int, default=2, help="importers fuzzed at once (default 2)")
    p.add_argument("--timeout", type=int, default=20, help="seconds per case before it is a hang")
    p.add_argument("--memory-gib", type=float, default=4.0, help="address-space limit of a worker")
    p.add_argument("--json", action="store_true", help="print the results as JSON too")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--seed-dir", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--rel", help=argparse.SUPPRESS)
    p.add_argument("--start", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--stop", type=int, default=0, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.worker:
        worker(a.worker, a.seed_dir, a.rel, a.start, a.stop, a.timeout, a.memory_gib, a.first)
        return 0
    seed_dir = Path(tempfile.mkdtemp(prefix="pop3d-fuzz-seeds-"))
    try:
        seeds = write_seeds(seed_dir)
        names = a.only.split(",") if a.only else list(seeds)
        with ThreadPoolExecutor(a.jobs) as pool:
            results = list(pool.map(lambda n: run_importer(n, seed_dir, seeds[n], a.cases, a.timeout,
                                                           a.memory_gib, a.first), names))
    finally:
        shutil.rmtree(seed_dir, ignore_errors=True)
    head = f"{'importer':16} {'cases':>5} {'valid':>5} {'clear':>5} {'traceback':>9} {'hang':>4} {'crash':>5} {'s':>5}"
    print(head)
    total = Counter()
    for r in results:
        c = r["counts"]
        total.update(c)
        total["cases"] += r["cases"]
        print(f"{r['importer']:16} {r['cases']:5d} {c.get('valid', 0):5d} {c.get('clear', 0):5d} "
              f"{c.get('traceback', 0):9d} {c.get('hang', 0):4d} {c.get('crash', 0):5d} {r['s']:5.0f}"
              + ("" if r["seed"] == "valid" else f"   (seed file: {r['seed']})")
              + (f"   multi-line errors: {c['multiline']}" if c.get("multiline") else ""))
    print(f"{'all':16} {total['cases']:5d} {total['valid']:5d} {total['clear']:5d} {total['traceback']:9d} "
          f"{total['hang']:4d} {total['crash']:5d}")
    for r in results:
        for kind, n in r["kinds"]:
            print(f"  {r['importer']}: {n} x {kind}")
        for case, rc in r["crashes"]:
            what = "hang" if rc == "hang" else f"crash (exit {rc})"
            print(f"  {r['importer']}: {what} at case {case}; reproduce: --only {r['importer']} "
                  f"--first {case} --cases {case + 1}")
    if a.json:
        print(json.dumps(results, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
