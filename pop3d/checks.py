"""Consistency checks of a loaded sequence (used by ``pop3d info``).

Each check returns human-readable problems; none modifies the data.
"""

from __future__ import annotations

import numpy as np

from .sequence import Sequence

__all__ = ["check_sequence", "reprojection_consistency"]


def reprojection_consistency(seq: Sequence, max_frames: int = 200) -> np.ndarray:
    """(C,) median px distance between the published 2D and the projection of the 3D.

    The published 2D equals ``cv2.projectPoints`` of the 3D with distortion to
    <0.001 px; a large value means wrong calibration, a wrong camera order or a
    2D file of another sequence. NaN where no frame has both.
    """
    F = seq.n_frames
    idx = np.linspace(0, F - 1, min(F, max_frames)).astype(int) if F else np.array([], int)
    out = np.full(len(seq.cameras), np.nan)
    for ci, cam in enumerate(seq.cameras):
        p3 = seq.points3d[idx]
        proj = cam.project(p3)
        d = np.linalg.norm(proj - seq.points2d[ci, idx], axis=-1)
        d = d[np.isfinite(d)]
        if d.size:
            out[ci] = float(np.median(d))
    return out


def check_sequence(seq: Sequence) -> list[str]:
    """Problems found in a sequence beyond those the reader already reported."""
    problems: list[str] = []
    for cam in seq.cameras:
        c = cam.center
        if not (0 < c[2] < 10000):
            problems.append(f"{cam.name}: camera centre z = {c[2]:.0f} mm is not above the floor")
        w, h = cam.size
        if not (0.3 * w < cam.K[0, 0] < 5 * w):
            problems.append(f"{cam.name}: fx = {cam.K[0, 0]:.1f} px is implausible for width {w}")
    rep = reprojection_consistency(seq)
    for cam, r in zip(seq.cameras, rep):
        if np.isfinite(r) and r > 0.5:
            problems.append(f"{cam.name}: published 2D differs from the projected 3D by "
                            f"{r:.2f} px (median); calibration or camera order may be wrong")
    for ci, (cam, s) in enumerate(zip(seq.cameras, seq.sync or [])):
        if s is None:
            continue
        n = seq.frame_counts[ci] if ci < len(seq.frame_counts) else seq.n_frames
        if s.last >= n + 1 or s.first < 0:
            problems.append(f"{cam.name}: sync flashes span video frames {s.first}..{s.last} "
                            f"but the video has {n} frames")
        ratio = s.rate_ratio()
        if not (2.5 < ratio < 4.5):
            problems.append(f"{cam.name}: {ratio:.3f} mo-cap frames per video frame "
                            "(expected about 100/30)")
    return problems
