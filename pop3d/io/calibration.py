"""The dataset's calibration and sync pickles (``CalibrationInfo/``).

* ``T-CamN-Intrinsics.p``: ``(K (3,3) float64, dist (1,5) float64)``
* ``T-CamN-Extrinsics.p``: ``(rvec (3,1), tvec (3,1))``, world -> camera, mm
* ``T-CamN-SyncArray.p``: ``(video frames (K,) int, Vicon frames (K,) int)``
  (a 2 x K array is accepted too)

Read with the restricted unpickler; written numpy-1-readable. The image size is
not in the pickles: it comes from the video, else from pop3d's sidecar
``POP3DAP_Data/pop3d_sequence.json``, else 3840 x 2160 (with a warning).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..camera import Camera
from ..errors import FormatError, Pop3dError
from ..pickles import dump_pickle, load_pickle
from ..sync import SyncMap
from ..video.probe import probe_video
from .layout import WORKSPACE_NAME

__all__ = ["read_intrinsics", "read_extrinsics", "read_sync", "write_camera_pickles",
           "write_sync", "video_size", "read_sidecar", "write_sidecar", "DEFAULT_SIZE"]

DEFAULT_SIZE = (3840, 2160)
SIDECAR = (WORKSPACE_NAME, "pop3d_sequence.json")


def _pair(path, obj, what: str):
    if isinstance(obj, np.ndarray) and obj.dtype != object and obj.ndim >= 1 and len(obj) == 2:
        obj = (obj[0], obj[1])
    if not isinstance(obj, (tuple, list)) or len(obj) < 2:
        raise FormatError(path, f"expected a pair ({what}), got {type(obj).__name__}")
    return np.asarray(obj[0], dtype=np.float64), np.asarray(obj[1], dtype=np.float64)


def read_intrinsics(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(K (3,3), dist (n,)) from an Intrinsics pickle."""
    K, d = _pair(path, load_pickle(path), "cameraMatrix, distCoeffs")
    if K.shape != (3, 3):
        raise FormatError(path, f"camera matrix must be 3x3, got shape {K.shape}")
    if d.size not in (4, 5, 8):
        raise FormatError(path, f"expected 4, 5 or 8 distortion coefficients, got {d.size}")
    return K, d.ravel()


def read_extrinsics(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(rvec (3,), tvec (3,)) from an Extrinsics pickle (world -> camera, mm)."""
    r, t = _pair(path, load_pickle(path), "rvec, tvec")
    if r.size != 3 or t.size != 3:
        raise FormatError(path, f"rvec and tvec must have 3 values, got {r.size} and {t.size}")
    return r.ravel(), t.ravel()


def read_sync(path: str | Path) -> SyncMap:
    """A SyncMap from a SyncArray pickle."""
    v, m = _pair(path, load_pickle(path), "video frames, Vicon frames")
    try:
        return SyncMap(np.rint(v).astype(np.int64), m)
    except ValueError as exc:
        raise FormatError(path, str(exc)) from None


def write_camera_pickles(cam: Camera, intrinsics_path, extrinsics_path) -> None:
    """Write a camera's Intrinsics and Extrinsics pickles in the published shapes."""
    dump_pickle((cam.K.copy(), cam.dist.reshape(1, -1).copy()), intrinsics_path)
    dump_pickle((cam.rvec.reshape(3, 1).copy(), cam.tvec.reshape(3, 1).copy()), extrinsics_path)


def write_sync(sync: SyncMap, path: str | Path) -> None:
    """Write a SyncArray pickle: (video frames int64, Vicon frames int64)."""
    dump_pickle(sync.to_arrays(), path)


def video_size(path: str | Path) -> tuple[int, int] | None:
    """(W, H) of a video's first video stream, or None if it cannot be opened."""
    try:
        return probe_video(path).size
    except Pop3dError:  # missing or unreadable video (FormatError included): caller warns
        return None


def read_sidecar(seq_dir: str | Path) -> dict:
    """pop3d's sequence sidecar (image sizes etc.), {} if absent."""
    p = Path(seq_dir).joinpath(*SIDECAR)
    if not p.exists():
        return {}
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise FormatError(p, f"not valid JSON: {exc}") from None


def write_sidecar(seq_dir: str | Path, data: dict) -> Path:
    """Write the sidecar atomically (merging with what is there)."""
    cur = read_sidecar(seq_dir)
    cur.update(data)
    return write_text(Path(seq_dir).joinpath(*SIDECAR), json.dumps(cur, indent=2) + "\n")
