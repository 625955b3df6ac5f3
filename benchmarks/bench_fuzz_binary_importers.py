"""Mutation fuzzing of the binary and peer-format importers (figures printed, never asserted).

For each importer (calibration pickle, C3D, DeepLabCut H5 table and fixed
format, SLEAP analysis H5, DeepLabCut CSV, Anipose TOML) it mutates a valid
file N times (byte flips, insertions, truncation; seeded numpy RNG) and counts

* ``ok``: valid data returned;
* ``clear``: a one-line Pop3dError (the promised outcome for bad input);
* ``traceback``: any other exception (a bug; the first two are printed);
* ``multiline``: a Pop3dError whose message spans lines.

A crash of HDF5 or ezc3d cannot end the run: they parse in a guarded child
process and a crash counts as ``clear``. The seed files are those of
``tests/formats/test_fuzz_binary_importers.py``.

Run::

    .venv/bin/python benchmarks/bench_fuzz_binary_importers.py [--cases 400] [--seed 0]
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests"), str(REPO / "tests" / "formats")]  # the fuzz test's mutators


class _Factory:
    def __init__(self, root: Path):
        self.root = root

    def mktemp(self, name: str) -> Path:
        d = self.root / name
        d.mkdir()
        return d


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import test_fuzz_binary_importers as fz

    from pop3d.errors import Pop3dError

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        seeds = fz.seeds.__wrapped__(_Factory(root))
        readers = {"pickle": (lambda p: fz.loads_pickle(p.read_bytes(), str(p)), "K.p"),
                   "c3d": (fz.read_c3d, "m.c3d"),
                   "dlc_table_h5": (fz.read_prediction_file, "p-Cam1.h5"),
                   "dlc_fixed_h5": (fz.read_prediction_file, "p-Cam1.h5"),
                   "sleap_h5": (fz.read_prediction_file, "a-Cam1.h5"),
                   "dlc_csv": (fz.read_prediction_file, "p-Cam1.csv"),
                   "toml": (fz.read_anipose_toml, "calibration.toml")}
        rng = np.random.default_rng(args.seed)
        print(f"{'importer':14s} {'cases':>6s} {'ok':>5s} {'clear':>6s} {'traceback':>9s} {'multiline':>9s} {'s':>6s}")
        for kind, (read, name) in readers.items():
            stats, t0 = collections.Counter(), time.perf_counter()
            path = root / name
            for _ in range(args.cases):
                flips = [(rng.random(), int(rng.integers(0, 256))) for _ in range(rng.integers(1, 7))]
                cut = rng.random() if rng.random() < 0.3 else None
                ins = bytes(rng.integers(0, 256, rng.integers(1, 9)).astype(np.uint8)) if rng.random() < 0.3 else None
                path.write_bytes(fz._mutate(seeds[kind], (flips, cut, ins)))
                try:
                    read(path)
                    stats["ok"] += 1
                except Pop3dError as exc:
                    stats["clear"] += 1
                    stats["multiline"] += "\n" in str(exc)
                except Exception as exc:  # noqa: BLE001 - counted, the point of the benchmark
                    stats["traceback"] += 1
                    if stats["traceback"] <= 2:
                        print(f"  {kind}: {type(exc).__name__}: {str(exc)[:160]}")
            print(f"{kind:14s} {args.cases:6d} {stats['ok']:5d} {stats['clear']:6d} {stats['traceback']:9d} "
                  f"{stats['multiline']:9d} {time.perf_counter() - t0:6.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
