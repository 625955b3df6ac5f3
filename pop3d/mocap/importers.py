"""Read any supported mo-cap file: Vicon Nexus CSV, C3D, or the dataset's ``Raw3DTrackingData.csv``."""

from __future__ import annotations

from pathlib import Path

from pop3d.errors import FormatError
from pop3d.mocap import MocapData

__all__ = ["read_mocap", "mocap_kind"]


def mocap_kind(path: str | Path) -> str:
    """``"c3d"``, ``"vicon"`` (a Nexus CSV with a Trajectories section) or ``"raw"`` (Raw3DTrackingData.csv)."""
    path = Path(path)
    if path.suffix.lower() == ".c3d":
        return "c3d"
    if path.suffix.lower() != ".csv":
        raise FormatError(path, "unknown mo-cap format (expected .c3d or .csv)")
    try:
        with path.open(encoding="utf-8-sig", errors="replace") as fh:
            head = [fh.readline() for _ in range(50)]
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    first = [ln.split(",")[0].strip() for ln in head]
    if "Frame" in first[:1] or "frame" in first[:1]:
        return "raw"
    return "vicon"


def read_mocap(path: str | Path, rate: float | None = None) -> MocapData:
    """Read a mo-cap file of any supported kind (see :func:`mocap_kind`).

    Parameters
    ----------
    path : str or Path
    rate : float, optional
        Expected rate (Vicon CSV: checked against the file; raw tracking CSV:
        the rate to record, 100 Hz by default; C3D: checked).
    """
    kind = mocap_kind(path)
    if kind == "c3d":
        from pop3d.mocap.c3d import read_c3d  # ezc3d, pandas: deferred, +0.6 s on `pop3d --help`

        data = read_c3d(path)
        if rate is not None and abs(data.rate - rate) > 1e-6 * rate:
            raise FormatError(path, f"point rate is {data.rate:g} Hz, expected {rate:g} Hz")
        return data
    if kind == "vicon":
        from pop3d.mocap.vicon import read_vicon_csv  # pandas: deferred, +0.45 s on `pop3d --help`

        return read_vicon_csv(path, rate)
    from pop3d.io.pipeline_files import read_raw_tracking  # pandas: deferred, +0.45 s on `pop3d --help`

    return read_raw_tracking(path, rate or 100.0)
