"""How close does ``pop3d assemble`` get to the truth of a ``pop3d synth --raw`` session?

    PYTHONPATH=. .venv/bin/python benchmarks/bench_assemble.py --seed 77 --birds 2 --seconds 10 \
        --resolution 1280x720 [--work DIR] [--reuse]

Prints, per camera: intrinsics (fx, fy error %, principal point px), pose (camera
centre mm, rotation deg; observations, markers found in the video, image coverage,
RMS px and the predicted centre 1-sigma mm), sync (largest error of the written SyncArray and of the
fitted map at the flashes, ms; drift error ppm), and the step timings. The goals
(issue 21): fx within 0.1 %, principal point within 1 px, centres within 4 mm and
0.05 deg, sync within 2 ms at every flash, drift within 20 ppm; and the acceptance: after
``annotate-sim`` (the original's GroundTruth/ copied in), ``run`` and ``validate``, the assembled
sequence's propagated 2D and 3D errors within 1.3x of the original's (``--acceptance FRAMES``),
per annotate-sim seed (``--click-seeds``), with the body-plan prior (the default) and without it
on both sides (``run --no-body-prior``). The second is the comparison on equal terms: the synthetic
original's ``<bird>.mp`` frames are anatomical and alike across birds, so its birds are priors for
each other, while every assembled ``.mp`` is about its own bird's markers (centroid, world axes at its
calmest second), and those frames share no body plan (docs/calibration.md, "The acceptance").
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).parents[1]
sys.path.insert(0, str(ROOT))

from pop3d.io.calibration import read_sidecar  # noqa: E402
from pop3d.io.dataset import read_sequence  # noqa: E402
from pop3d.pickles import load_pickle  # noqa: E402
from pop3d.synth.raw import _cameras  # noqa: E402


def _run(*args) -> float:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pop3d", *map(str, args)], capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        sys.exit(f"pop3d {' '.join(map(str, args[:2]))} failed ({r.returncode}): {r.stderr.strip()[-800:]}")
    return time.perf_counter() - t


def evaluate(seq_dir: Path, built: Path) -> list[dict]:
    """Per camera, the errors of the assembled sequence ``built`` against the truth of ``seq_dir``."""
    truth = json.loads((seq_dir / "GroundTruth" / "truth.json").read_text())
    clocks = truth["clocks"]
    true_cams = {c.name: c for c in _cameras(truth)}
    seq = read_sequence(built)
    rows_side = read_sidecar(built)["assembly"]
    side = {r["camera"]: r for r in rows_side if r["step"] == "sync"}
    ext = {r["camera"]: r for r in rows_side if r["step"] == "extrinsics"}
    rows = []
    for cam in seq.cameras:
        t = true_cams[cam.name]
        R1, R2 = cv2.Rodrigues(cam.rvec)[0], cv2.Rodrigues(t.rvec)[0]
        ang = np.degrees(np.arccos(np.clip((np.trace(R1 @ R2.T) - 1) / 2, -1, 1)))
        v, m = load_pickle(built / "CalibrationInfo" / f"{seq.name}-{cam.name}-SyncArray.p")
        true_m = clocks["mocap_first_frame"] + (clocks["video_t0"] + np.asarray(v) / clocks["video_rate_true"]) \
            * clocks["mocap_rate"]
        b_true = clocks["mocap_rate"] / clocks["video_rate_true"]
        fps = clocks["video_fps"]
        drift_true = (b_true * fps / clocks["mocap_rate"] - 1) * 1e6
        flashes = np.asarray(v, dtype=np.float64)
        fit = side[cam.name]["map_a"] + side[cam.name]["map_b"] * flashes
        drift = side[cam.name]["drift_ppm"]
        rows.append({
            "camera": cam.name,
            "fx_pct": 100 * (cam.K[0, 0] / t.K[0, 0] - 1), "fy_pct": 100 * (cam.K[1, 1] / t.K[1, 1] - 1),
            "pp_px": float(np.hypot(*(cam.K[:2, 2] - t.K[:2, 2]))),
            "centre_mm": float(np.linalg.norm(cam.center - t.center)), "angle_deg": float(ang),
            "sync_array_ms": float(np.max(np.abs(m - true_m)) / clocks["mocap_rate"] * 1e3),
            "map_at_flashes_ms": float(np.max(np.abs(fit - true_m)) / clocks["mocap_rate"] * 1e3),
            "drift_err_ppm": None if drift is None else float(drift - drift_true), "drift_true_ppm": drift_true,
            "drift_bound_ppm": side[cam.name].get("drift_bound_ppm"),
            "marker_lag_ms": side[cam.name].get("marker_lag_ms"),
            "marker_lag_sd_ms": side[cam.name].get("marker_lag_sd_ms"),
            "marker_drift_err_ppm": _minus(side[cam.name].get("marker_drift_ppm"), drift_true),
            "marker_drift_sd_ppm": side[cam.name].get("marker_drift_sd_ppm"),
            "marker_sigma_inflation": side[cam.name].get("marker_sigma_inflation"),
            "flash_edge_miss_ms": side[cam.name].get("flash_edge_miss_ms"),
            "drift_in_bound": _in_bound(drift, side[cam.name], drift_true,
                                        (side[cam.name]["map_b"] * fps / clocks["mocap_rate"] - 1) * 1e6),
            "click_lag_ms": side[cam.name].get("click_lag_ms"),
            "n_obs": ext[cam.name].get("n_observations", ext[cam.name].get("n_inliers")),
            "n_blobs": ext[cam.name].get("n_blobs"), "coverage": ext[cam.name].get("image_coverage"),
            "centre_sd_mm": ext[cam.name].get("centre_sd_mm"), "rms_px": ext[cam.name].get("rms_px"),
        })
    return rows


def _minus(x, y):
    return None if x is None else float(x - y)


def _in_bound(drift, side: dict, drift_true: float, kept_ppm: float) -> float:
    """1.0 when the true drift is within what the report says: within 20 ppm (the goal) of an identified
    drift, else within ``drift_bound_ppm`` (3 sigma) of the rate the map kept (``kept_ppm``)."""
    if drift is not None and side.get("drift_identified", not side.get("drift_held")):
        return float(abs(drift - drift_true) <= 20.0)
    return float(abs(kept_ppm - drift_true) <= side.get("drift_bound_ppm", 200.0))


def _json(*args) -> dict:
    r = subprocess.run([sys.executable, "-m", "pop3d", *map(str, args), "--json"], capture_output=True, text=True,
                       cwd=ROOT)
    if r.returncode != 0:
        sys.exit(f"pop3d {' '.join(map(str, args[:2]))} failed ({r.returncode}): {r.stderr.strip()[-800:]}")
    return json.loads(r.stdout)


def acceptance(seq_dir: Path, built: Path, frames: int, work: Path, seed: int = 0, body_prior: bool = True) -> dict:
    """Propagated 2D (px) and 3D (mm) errors of the original and the assembled sequence after the same
    ``annotate-sim`` (the original's GroundTruth/ copied into the assembled one; click seed ``seed``), ``run``
    (``--no-body-prior`` unless ``body_prior``) and ``validate``.

    Each runs in its own workspace under ``work`` (the sequences' own files are not touched)."""
    if not (built / "GroundTruth").exists():
        shutil.copytree(seq_dir / "GroundTruth", built / "GroundTruth")
    out = {}
    for key, seq in (("original", seq_dir), ("assembled", built)):
        ws = work / f"ws-{key}"
        if ws.exists():
            shutil.rmtree(ws)
        _json("annotate-sim", seq, "--workspace", ws, "--frames", frames, "--seed", seed)
        _json("run", seq, "--workspace", ws, *([] if body_prior else ["--no-body-prior"]))
        p = _json("validate", seq, "--workspace", ws).get("propagation", {})
        out[key] = {"2d_px": p.get("rmse_2d_px_clean"), "3d_mm": p.get("rmse_3d_mm_clean")}
    out["ratio_2d"] = out["assembled"]["2d_px"] / out["original"]["2d_px"]
    out["ratio_3d"] = out["assembled"]["3d_mm"] / out["original"]["3d_mm"]
    return out


def _print_acceptance(frames: int, seeds, seq_dir: Path, built: Path, work: Path) -> None:
    for body_prior in (True, False):
        label = "with the body-plan prior" if body_prior else "without it on both (--no-body-prior)"
        for seed in seeds:
            acc = acceptance(seq_dir, built, frames, work, seed, body_prior)
            o, b = acc["original"], acc["assembled"]
            verdict = "met" if max(acc["ratio_2d"], acc["ratio_3d"]) <= 1.3 else "MISSED"
            print(f"acceptance ({frames} annotated frames, click seed {seed}, {label}): propagated 2D "
                  f"{o['2d_px']:.3f} -> {b['2d_px']:.3f} px (x{acc['ratio_2d']:.2f}), 3D {o['3d_mm']:.3f} -> "
                  f"{b['3d_mm']:.3f} mm (x{acc['ratio_3d']:.2f}); target x1.3: {verdict}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=77)
    ap.add_argument("--birds", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--resolution", default="1280x720")
    ap.add_argument("--work", type=Path, help="folder to keep the session in (default: a temporary one)")
    ap.add_argument("--reuse", action="store_true", help="reuse the session in --work")
    ap.add_argument("--reuse-assembled", action="store_true",
                    help="with --reuse, also reuse the assembled sequence in --work (evaluate only)")
    ap.add_argument("--click-seeds", default="0", help="annotate-sim seeds of the acceptance, comma-separated "
                                                      "(default 0)")
    ap.add_argument("--markers-in-video", action="store_true", help="pass --markers-in-video to assemble")
    ap.add_argument("--acceptance", type=int, default=20, metavar="FRAMES",
                    help="annotated frames of the 1.3x acceptance (annotate-sim, run, validate; 0: skip; default 20)")
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="bench-assemble-"))
    ds, out = work / "synth", work / "assembled"
    t_synth = 0.0
    if not (a.reuse and ds.exists()):
        t_synth = _run("synth", ds, "--birds", a.birds, "--seconds", a.seconds, "--seed", a.seed,
                       "--resolution", a.resolution, "--raw", "--no-progress")
    raw = next((ds / "raw").iterdir())
    seq_dir = next(ds.glob(f"Pigeon*/{raw.name}"))
    t_asm = 0.0
    if not (a.reuse and a.reuse_assembled and out.exists()):
        if out.exists():
            shutil.rmtree(out)
        t_asm = _run("assemble", raw, "--out", out, *(["--markers-in-video"] if a.markers_in_video else []))
    rows = evaluate(seq_dir, next(out.glob(f"Pigeon*/{raw.name}")))
    print(f"session seed {a.seed}, {a.birds} birds, {a.seconds:g} s, {a.resolution}; synth {t_synth:.0f} s, "
          f"assemble {t_asm:.0f} s (shared 2-core machine)")
    keys = ["fx_pct", "fy_pct", "pp_px", "centre_mm", "angle_deg", "sync_array_ms", "map_at_flashes_ms",
            "drift_err_ppm", "drift_true_ppm", "drift_bound_ppm", "drift_in_bound", "click_lag_ms", "marker_lag_ms",
            "marker_lag_sd_ms", "marker_drift_err_ppm", "marker_drift_sd_ppm", "marker_sigma_inflation",
            "flash_edge_miss_ms", "n_obs", "n_blobs", "coverage", "rms_px", "centre_sd_mm"]
    print("camera " + " ".join(f"{k[:13]:>13}" for k in keys))
    for r in rows:
        print(f"{r['camera']:6} " + " ".join(f"{r[k]:13.4f}" if r[k] is not None else f"{'-':>13}" for k in keys))
    if a.acceptance:
        seeds = [int(x) for x in a.click_seeds.split(",")]
        _print_acceptance(a.acceptance, seeds, seq_dir, next(out.glob(f"Pigeon*/{raw.name}")), work)
    print("drift_err_ppm: the map's drift (drift_bound_ppm: 3 sigma); SyncArray pairs are whole "
          "mo-cap frames (rounding up to ~1.7 ms), map_at_flashes_ms is the fitted map")


if __name__ == "__main__":
    main()
