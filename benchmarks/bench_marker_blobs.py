"""How well are mo-cap markers found in a synthetic session's videos, and how well do they pose each camera?

    PYTHONPATH=. .venv/bin/python benchmarks/bench_marker_blobs.py SEQUENCE_DIR [--start-deg 0.3] [--seed 1]

SEQUENCE_DIR is a ``pop3d synth`` sequence (with its ``GroundTruth/``). With the true sync, each camera
starts from its true pose turned by ``--start-deg`` and moved by 10 mm (about what the clicks give), finds
the markers (:func:`pop3d.assemble.blobs.find_marker_blobs` steps) and poses itself on them. Prints per
camera: candidates, the voted first-pose shift, matches per pass, observations and their image coverage,
the detector's error against the true projections (mean, sd px: the bias of a ball lit from above), the
pose's centre (mm) and angle (deg) errors, the centre's predicted 1-sigma (from the residuals as if
independent, and cluster-robust by marker: :func:`pop3d.calib.posetime.centre_sd_clustered`),
and seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).parents[1]
sys.path.insert(0, str(ROOT))

from pop3d.assemble import blobs  # noqa: E402
from pop3d.calib import posetime  # noqa: E402
from pop3d.calib.extrinsics import image_coverage  # noqa: E402
from pop3d.io.dataset import read_sequence  # noqa: E402
from pop3d.io.pipeline_files import raw_tracking_path, read_raw_tracking  # noqa: E402
from pop3d.synth.raw import _cameras  # noqa: E402


def _angle_deg(a, b) -> float:
    R = cv2.Rodrigues(a.rvec)[0] @ cv2.Rodrigues(b.rvec)[0].T
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequence", type=Path)
    ap.add_argument("--start-deg", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    seq = read_sequence(a.sequence)
    truth = json.loads((a.sequence / "GroundTruth" / "truth.json").read_text())
    cl = truth["clocks"]
    mocap = read_raw_tracking(raw_tracking_path(a.sequence), cl["mocap_rate"])
    cols = np.array([i for i, lab in enumerate(mocap.labels) if any(lab.startswith(b + "_") for b in seq.birds)])
    groups = np.array([next(k for k, b in enumerate(seq.birds) if mocap.labels[i].startswith(b + "_")) for i in cols])

    def v2m(v):
        return cl["mocap_first_frame"] + (cl["video_t0"] + np.asarray(v) / cl["video_rate_true"]) * cl["mocap_rate"]

    rng = np.random.default_rng(a.seed)
    print(f"{a.sequence.name}: {truth['resolution']}, start {a.start_deg:g} deg + 10 mm off, true sync")
    for c, cam in enumerate(_cameras(truth)):
        t0 = time.perf_counter()
        dr = rng.normal(size=3)
        start = cam.with_pose(cam.rvec + dr * np.radians(a.start_deg) / np.linalg.norm(dr),
                              cam.tvec + rng.normal(0, 10 / np.sqrt(3), 3))
        X, uv, rad = blobs._marker_tracks(start, mocap, cols, v2m, cl["n_video"])
        cands = blobs.find_candidates(seq.video_paths[c], uv, rad)
        found, posed = blobs.locate_markers(cands, start, (X, rad), cols, groups=groups)
        X3 = found.points3d(mocap, v2m)
        e = found.px - cam.project(X3)
        ok = np.isfinite(X3).all(1)
        sd = posetime.centre_sd_clustered(posed, X3[ok], found.px[ok], found.columns[ok]) \
            if ok.sum() > 12 else (float("nan"),) * 2
        print(f"{cam.name}: {found.stats['n_candidates']} candidates, shift {found.stats['first_pose_offset_px']} px, "
              f"matches {found.stats['matches_per_pass']}, {found.frames.size} observations covering "
              f"{100 * image_coverage(found.px, cam.size):.1f}% of the image; detector error mean "
              f"{np.round(e.mean(0), 2)} sd {np.round(e.std(0), 2)} px; centre {np.linalg.norm(posed.center - cam.center):.1f} mm "
              f"(start {np.linalg.norm(start.center - cam.center):.0f}), angle {_angle_deg(posed, cam):.3f} deg "
              f"(start {_angle_deg(start, cam):.2f}); predicted centre 1-sigma {sd[0]:.1f} mm (independent "
              f"observations), {sd[1]:.1f} mm (clustered by marker); {time.perf_counter() - t0:.0f} s",
              flush=True)
    print("(shared machine: see uptime for the load)")


if __name__ == "__main__":
    main()
