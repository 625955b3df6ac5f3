"""Per-frame 3D keypoints with calibration, for 2D -> 3D lifting models.

One ``lift3d/<split>/<sequence>.npz`` per split and sequence, plus
``lift3d/index.json`` listing them. Each npz holds (N selected frames):

==================  ===================  ==========================================
``frames``          (N,) int64           video frame numbers
``points3d``        (N, B, K, 3) f8      world mm (Vicon frame, z up); NaN = missing
``points2d``        (C, N, B, K, 2) f8   px, OpenCV pixel centres; NaN = not labelled
``visibility``      (C, N, B, K) int8    0 missing / outside, 1 occluded, 2 visible
``K``               (C, 3, 3) f8         intrinsics, px
``dist``            (C, 8) f8            OpenCV distortion k1, k2, p1, p2, k3, k4, k5, k6
``rvec``, ``tvec``  (C, 3) f8            world -> camera (rad, mm): X_c = R X_w + t
``image_size``      (C, 2) int64         W, H px
``camera_names``    (C,) str
``birds``           (B,) str
``keypoint_names``  (K,) str
``skeleton``        (E, 2) int64         keypoint index pairs
==================  ===================  ==========================================

A frame is included when at least one of its images was selected; the 2D of
cameras whose image was not selected is NaN with visibility 0.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..atomic import write_bytes, write_text
from ..errors import Pop3dError

__all__ = ["write_lift3d", "read_lift3d"]


def write_lift3d(selection, out) -> list[Path]:
    """Write the lifting npz files and ``lift3d/index.json``."""
    out = Path(out)
    im = selection.images
    written, index = [], []
    for si, src in enumerate(selection.sources):
        if src.points3d is None or src.cameras is None:
            raise Pop3dError(f"{src.name}: lift3d needs 3D keypoints and a calibration")
        for s in selection.splits:
            sel = (im["source"] == si) & (im["split"] == s)
            if not sel.any():
                continue
            rows = np.unique(im["row"][sel])
            mask = np.zeros((len(src.camera_names), rows.size), dtype=bool)
            mask[im["camera"][sel], np.searchsorted(rows, im["row"][sel])] = True
            lab = selection.labelled[si][:, rows] & mask[..., None, None]
            p2 = np.where(lab[..., None], src.points2d[:, rows], np.nan)
            vis = np.where(lab, src.visibility[:, rows], 0).astype(np.int8)
            arrays = _calibration(src)
            arrays.update(frames=src.frames[rows], points3d=src.points3d[rows], points2d=p2,
                          visibility=vis, birds=np.asarray(src.birds),
                          keypoint_names=np.asarray(src.keypoint_names),
                          skeleton=_skeleton(src.species))
            rel = f"lift3d/{s}/{src.name}.npz"
            buf = io.BytesIO()
            np.savez_compressed(buf, **arrays)
            written.append(write_bytes(out / rel, buf.getvalue()))
            index.append({"split": s, "sequence": src.name, "file": rel, "frames": int(rows.size)})
    written.append(write_text(out / "lift3d" / "index.json", json.dumps(index, indent=1)))
    return written


def _calibration(src) -> dict:
    cams = src.cameras
    dist = np.zeros((len(cams), 8))
    for c, cam in enumerate(cams):
        dist[c, :cam.dist.size] = cam.dist
    return {"K": np.stack([c.K for c in cams]), "dist": dist,
            "rvec": np.stack([c.rvec for c in cams]), "tvec": np.stack([c.tvec for c in cams]),
            "image_size": np.asarray([c.size for c in cams], dtype=np.int64),
            "camera_names": np.asarray([c.name for c in cams])}


def _skeleton(species) -> np.ndarray:
    names = list(species.keypoint_names)
    pairs = [[names.index(a), names.index(b)] for a, b in species.skeleton
             if a in names and b in names]
    return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)


def read_lift3d(path) -> dict:
    """Load one lift3d npz into a dict of arrays."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
