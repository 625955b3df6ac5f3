"""End-to-end wall time and peak RSS of each step at the paper's scale (issue 15).

For each length it makes a synthetic session (``pop3d synth --birds 10 --no-video``,
4K by default), simulated clicks, then times ``pop3d run``, ``pop3d qa`` and
``pop3d export --format coco --no-images``, each as its own process; the peak
RSS is that process's ``ru_maxrss`` and its CPU time ``ru_utime + ru_stime``
(``os.wait4``).  Growth with sequence length should be linear.  On a shared,
loaded machine the wall time mostly measures the load: the CPU column is the
figure to compare between runs there (on an idle machine wall ~ CPU + disk waits).

    PYTHONPATH=. python benchmarks/bench_e2e.py --seconds 300 1200
    PYTHONPATH=. python benchmarks/bench_e2e.py --seconds 300 --keep /tmp/e2e   # reuse the session
    PYTHONPATH=. python benchmarks/bench_e2e.py --seconds 1200 --steps run qa --repeat 2
    python benchmarks/bench_e2e.py --seconds 1200 --keep /tmp/e2e --repeat 3 --against /tmp/base

``--against CHECKOUT`` compares this checkout with another one (``git worktree add /tmp/base
COMMIT``) on the same session: each round runs the steps with this code, then with that code
(each side's ``qa`` and ``export`` read its own ``run``'s results), so the two sides meet the
same load. Every step runs from the temporary folder with ``PYTHONPATH`` naming its checkout
(``python -m`` run inside a checkout would put that checkout first on the path).

Prints one table row per step and length, plus the load average and ``host s``: the seconds
of a fixed single-threaded numpy workload timed just before the step (:func:`host_seconds`).
The machines here run faster and slower by up to 1.5x over the day, CPU time included (other
tenants share the memory and caches); ``host s`` is a rough gauge of that, one core's worth:
it does not see everything that slows two busy threads, so compare sides of ``--against``
over several rounds rather than single rows.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STEPS = ("run", "qa", "export")


HERE = Path(__file__).resolve().parents[1]  # this checkout


def timed(argv: list[str], code: Path = HERE) -> tuple[float, float, float, int, float]:
    """Run ``python -m pop3d argv`` with the checkout ``code`` first on the path, from the
    temporary folder; return (wall s, CPU s, peak RSS GiB, exit code, 1-min load after)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(code), os.environ.get("PYTHONPATH", "")])}
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "pop3d", *argv], env=env, cwd=tempfile.gettempdir(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        print(f"  pop3d {' '.join(argv)} -> exit {proc.returncode}: {err.strip()[-400:]}")
    return (wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 2**20, proc.returncode,
            os.getloadavg()[0])


def host_seconds() -> float:
    """Seconds of a fixed single-threaded workload (sorts and element-wise passes over 32 MB
    arrays, about 0.5 s on an unloaded machine here): how fast this machine runs right now."""
    import numpy as np

    a = np.random.default_rng(0).random(4_000_000)
    start = time.perf_counter()
    for _ in range(4):
        np.sort(a)
        np.exp(a).sum()
        (a * a + a).sum()
    return time.perf_counter() - start


def session(root: Path, seconds: float, birds: int, resolution: str) -> tuple[Path, list]:
    rows = []
    if not any(root.glob("Pigeon*/Sequence*")):
        rows.append(("synth", *timed(["synth", str(root), "--birds", str(birds), "--seconds",
                                      str(seconds), "--no-video", "--resolution", resolution,
                                      "--no-progress"]), float("nan")))
    seq = next(root.glob("Pigeon*/Sequence*"))
    if not (seq / "POP3DAP_Data" / "Data" / f"{seq.name}.annotations.csv").exists():
        rows.append(("annotate-sim", *timed(["annotate-sim", str(seq)]), float("nan")))
    return seq, rows


def step_argv(step: str, seq: Path, out: Path) -> list[str]:
    if step == "export":
        return ["export", str(seq), "--format", "coco", "--no-images", "--out", str(out)]
    return [step, str(seq)]


def print_medians(seconds: float, rows: list) -> None:
    """One line per step timed more than once: median, lowest and highest wall and CPU seconds
    (and the host workload's seconds beside them)."""
    import statistics

    for name in dict.fromkeys(r[0] for r in rows):
        runs = [r for r in rows if r[0] == name]
        if len(runs) > 1:
            wall, cpu, host = [r[1] for r in runs], [r[2] for r in runs], [r[6] for r in runs]
            print(f"{seconds:>7.0f}s {name:>21} median wall {statistics.median(wall):.1f} s "
                  f"({min(wall):.1f}-{max(wall):.1f}), CPU {statistics.median(cpu):.1f} s "
                  f"({min(cpu):.1f}-{max(cpu):.1f}) over {len(runs)} runs; host "
                  f"{min(host):.2f}-{max(host):.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, nargs="+", default=[300, 1200])
    parser.add_argument("--birds", type=int, default=10)
    parser.add_argument("--resolution", default="3840x2160")
    parser.add_argument("--steps", nargs="+", default=list(STEPS), choices=STEPS)
    parser.add_argument("--keep", type=Path, help="folder for the sessions (kept, reused)")
    parser.add_argument("--repeat", type=int, default=1, help="time each step this many times")
    parser.add_argument("--against", type=Path, help="another checkout to time in turn with this one")
    args = parser.parse_args()
    base = args.keep or Path(tempfile.mkdtemp(prefix="pop3d_e2e_"))
    print(f"load average before: {os.getloadavg()}")
    print(f"{'length':>8} {'step':>21} {'wall s':>8} {'CPU s':>7} {'peak GiB':>9} {'rc':>3} {'load':>5} "
          f"{'host s':>6}")
    try:
        for seconds in args.seconds:
            root = base / f"s{int(seconds)}"
            seq, rows = session(root, seconds, args.birds, args.resolution)
            sides = [("", HERE)] + ([("against ", args.against.resolve())] if args.against else [])
            for _ in range(max(1, args.repeat)):
                for label, code in sides:
                    for step in args.steps:
                        out = base / f"coco{int(seconds)}"
                        shutil.rmtree(out, ignore_errors=True)
                        host = host_seconds()
                        rows.append((label + step, *timed(step_argv(step, seq, out), code), host))
            for name, wall, cpu, rss, rc, load, host in rows:
                print(f"{seconds:>7.0f}s {name:>21} {wall:8.1f} {cpu:7.1f} {rss:9.2f} {rc:3d} {load:5.1f} "
                      f"{host:6.2f}", flush=True)
            print_medians(seconds, rows)
    finally:
        if args.keep is None:
            shutil.rmtree(base, ignore_errors=True)
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
