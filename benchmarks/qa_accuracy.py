"""QA accuracy on synthetic sessions (several seeds): flags and gap filling.

Run: .venv/bin/python benchmarks/qa_accuracy.py [--birds 3] [--seconds 60] [--seeds 1,2,3,4,5]
Each seed: ``pop3d.synth.synthesize(..., video=False)`` (3 % corrupted poses,
detector sigma 3 px at 4K with 3 % gross errors), then ``run_qa`` and
``evaluate_gapfill``; prints recall on corrupted poses and precision (against
listed faults, and against "annotation wrong": faults or > 10 mm from the truth)
for the detector, detector-free and combined flags, and the gap-fill RMSE
against the published mo-cap and against the true points.
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import numpy as np

from pop3d.io.dataset import read_sequence
from pop3d.io.metadata import find_sequences
from pop3d.qa.accuracy import true_points3d, flag_accuracy
from pop3d.qa.gapfill_eval import evaluate_gapfill
from pop3d.qa.mocapqa import load_mocap_quality
from pop3d.qa.predictions import load_predictions
from pop3d.qa.report import run_qa
from pop3d.synth import synthesize


def one(root: Path, birds: int, seconds: float, seed: int) -> dict:
    synthesize(root, birds=birds, seconds=seconds, seed=seed, video=False, progress=False)
    path = find_sequences(root)[0]
    seq = read_sequence(path)
    pred = load_predictions(path / "Predictions", seq.camera_names, seq.birds,
                            seq.species.keypoint_names, seq.n_frames)
    res = run_qa(seq, pred, load_mocap_quality(seq))
    acc = flag_accuracy(seq, res.flags)
    gf = evaluate_gapfill(seq.points3d, seq.species, pred, seq.cameras, seed=seed)
    gt = evaluate_gapfill(seq.points3d, seq.species, pred, seq.cameras, seed=seed,
                          reference=true_points3d(seq))
    return {"acc": acc, "gap_mocap": gf.mean_rmse, "gap_truth": gt.mean_rmse, "methods": gf.methods}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--birds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seeds", default="1,2,3,4,5")
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            r = one(Path(tmp), args.birds, args.seconds, seed)
        rows.append(r)
        a = r["acc"]
        print(f"seed {seed}: {a['n_corrupted']} corrupted, {a['n_faulty']} faulty, {a['n_wrong']} wrong units")
        for g in ("detector", "detector_free", "combined"):
            x = a[g]
            print(f"  {g:<14} flagged {x['flagged']:5d}  recall {x['recall_corrupted']:.3f}  "
                  f"precision(faults) {x['precision_faulty']:.3f}  precision(wrong) {x['precision_wrong']:.3f}")
        print("  gap fill RMSE mm vs mo-cap " + ", ".join(f"{m} {v:.2f}" for m, v in zip(r["methods"], r["gap_mocap"]))
              + " | vs truth " + ", ".join(f"{m} {v:.2f}" for m, v in zip(r["methods"], r["gap_truth"])))
    print("\nmean over seeds")
    for g in ("detector", "detector_free", "combined"):
        rec = np.mean([r["acc"][g]["recall_corrupted"] for r in rows])
        pf = np.nanmean([r["acc"][g]["precision_faulty"] for r in rows])
        pw = np.nanmean([r["acc"][g]["precision_wrong"] for r in rows])
        mn = np.min([r["acc"][g]["recall_corrupted"] for r in rows])
        print(f"  {g:<14} recall {rec:.3f} (min {mn:.3f})  precision(faults) {pf:.3f}  precision(wrong) {pw:.3f}")
    gm = np.mean([r["gap_mocap"] for r in rows], axis=0)
    gt = np.mean([r["gap_truth"] for r in rows], axis=0)
    print("  gap fill mean RMSE mm vs mo-cap " + ", ".join(f"{m} {v:.2f}" for m, v in zip(rows[0]["methods"], gm)))
    print("  gap fill mean RMSE mm vs truth  " + ", ".join(f"{m} {v:.2f}" for m, v in zip(rows[0]["methods"], gt)))


if __name__ == "__main__":
    main()
