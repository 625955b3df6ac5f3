"""Which part of an assembled sequence costs its propagated keypoints their accuracy?

    PYTHONPATH=. .venv/bin/python benchmarks/assemble_ablation.py WORK [--click-seed 0] [--frames 20]

``WORK`` is a ``benchmarks/bench_assemble.py --work WORK`` folder (``synth/`` the original,
``assembled/`` what ``pop3d assemble`` made of its raw materials). Builds copies of the original
sequence with one part taken from the assembled one: its cameras (``Intrinsics`` and
``Extrinsics`` pickles), its sync (``SyncArray`` pickles), its mo-cap files
(``POP3DAP_Data/Data``: ``Raw3DTrackingData.csv`` and the ``<bird>.mp`` marker templates), or
all three; gives every copy the same clicks (``annotate-sim`` on the original, copied), then
``run`` (with the body-plan prior, and with ``--no-body-prior``) and ``validate``, and prints each
copy's propagated 2D / 3D errors and their ratio to the original's. Videos and ``GroundTruth/``
are linked, not copied; everything is written under ``WORK/ablation/``.
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

from bench_assemble import _json  # the same pop3d subprocess, from the repository root

#: copy name -> (cameras, sync, mo-cap files) taken from the assembled sequence
PARTS = {"original": (0, 0, 0), "cameras": (1, 0, 0), "sync": (0, 1, 0), "mocap": (0, 0, 1), "all": (1, 1, 1)}


def _hybrid(dest: Path, orig_root: Path, seq_o: Path, seq_a: Path, cams: int, sync: int, mocap: int) -> Path:
    """A copy of the original sequence ``seq_o`` under ``dest`` with the chosen parts from ``seq_a``."""
    seq = dest / seq_o.relative_to(orig_root)
    seq.mkdir(parents=True)
    shutil.copy(orig_root / "Pop3DMetadata.csv", dest / "Pop3DMetadata.csv")
    for sub in ("Videos", "GroundTruth"):
        os.symlink(seq_o / sub, seq / sub)
    (seq / "CalibrationInfo").mkdir()
    for f in (seq_o / "CalibrationInfo").iterdir():
        kind = f.name.rsplit("-", 1)[-1]
        take = (cams and kind in ("Intrinsics.p", "Extrinsics.p")) or (sync and kind == "SyncArray.p")
        shutil.copy((seq_a if take else seq_o) / "CalibrationInfo" / f.name, seq / "CalibrationInfo" / f.name)
    shutil.copytree(seq_o / "POP3DAP_Data", seq / "POP3DAP_Data", ignore=shutil.ignore_patterns("Data"))
    shutil.copytree((seq_a if mocap else seq_o) / "POP3DAP_Data" / "Data", seq / "POP3DAP_Data" / "Data")
    return seq


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", type=Path, help="a bench_assemble.py --work folder")
    ap.add_argument("--click-seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=20)
    a = ap.parse_args()
    orig_root, asm_root = a.work / "synth", a.work / "assembled"
    seq_o = next(orig_root.glob("Pigeon*/Sequence*"))
    seq_a = next(asm_root.glob(f"Pigeon*/{seq_o.name}"))
    out = a.work / "ablation"
    shutil.rmtree(out, ignore_errors=True)
    clicks = out / "clicks"
    _json("annotate-sim", seq_o, "--workspace", clicks, "--frames", a.frames, "--seed", a.click_seed)
    print(f"{a.work}: {a.frames} annotated frames, click seed {a.click_seed}; propagated 2D px / 3D mm (ratio)")
    for prior in (True, False):
        base = None
        print("with the body-plan prior" if prior else "without it (--no-body-prior)")
        for name, parts in PARTS.items():
            seq = _hybrid(out / f"{name}-{int(prior)}", orig_root, seq_o, seq_a, *parts)
            ws = out / f"ws-{name}-{int(prior)}"
            (ws / "Data").mkdir(parents=True)
            for f in (clicks / "Data").glob("*annotations.csv"):
                shutil.copy(f, ws / "Data" / f.name)
            _json("run", seq, "--workspace", ws, *([] if prior else ["--no-body-prior"]))
            p = _json("validate", seq, "--workspace", ws)["propagation"]
            e = (p["rmse_2d_px_clean"], p["rmse_3d_mm_clean"])
            base = base or e
            print(f"  {name:9} {e[0]:.3f} px (x{e[0] / base[0]:.2f})  {e[1]:.3f} mm (x{e[1] / base[1]:.2f})",
                  flush=True)


if __name__ == "__main__":
    main()
