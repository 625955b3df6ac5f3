"""The raw materials of one recording (``RAW_TRIAL``), as ``pop3d synth --raw`` writes them.

::

    RAW_TRIAL/videos/*CamN*.mp4      one video per camera (the camera from its name)
    RAW_TRIAL/mocap/*.csv|*.c3d      the mo-cap export (one file)
    RAW_TRIAL/board/CamN/            ChArUco views of each camera (images or one video)
    RAW_TRIAL/marker_clicks.csv      camera,frame,subject,marker,x,y (optional; --clicks)
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import FormatError, Pop3dError
from ..names import check_name

__all__ = ["RawTrial", "find_raw_trial", "raw_trial_from", "read_clicks", "CLICK_COLUMNS"]

CLICK_COLUMNS = ["camera", "frame", "subject", "marker", "x", "y"]
_VIDEO_SUFFIXES = {".mp4", ".mov", ".avi", ".mkv", ".m4v"}


@dataclass
class RawTrial:
    """Paths of one recording's raw materials (cameras in CamN order)."""

    root: Path
    cameras: list[str]
    videos: dict
    boards: dict
    mocap: Path
    clicks: Path | None


def _camera_of(path: Path) -> str | None:
    from ..names import camera_name

    try:
        return camera_name(None, path.name)
    except Pop3dError:
        return None


def find_raw_trial(root, clicks=None) -> RawTrial:
    """Find the videos, board views, mo-cap file and clicks of ``root``; errors name what is missing."""
    root = Path(root)
    if not root.is_dir():
        raise Pop3dError(f"{root}: no such folder")
    videos = {}
    for p in sorted((root / "videos").glob("*")) if (root / "videos").is_dir() else []:
        cam = _camera_of(p) if p.suffix.lower() in _VIDEO_SUFFIXES else None
        if cam:
            if cam in videos:
                raise Pop3dError(f"{root / 'videos'}: two videos for {cam} ({videos[cam].name}, {p.name})")
            videos[cam] = p
    if not videos:
        raise Pop3dError(f"{root / 'videos'}: no video named by its camera (e.g. T-Cam1.mp4)")
    boards = {}
    for cam in videos:
        d = root / "board" / cam
        if not d.exists():
            raise Pop3dError(f"{d}: no board views for {cam} (board/{cam}/ with images or a video)")
        boards[cam] = d
    found = sorted(p for p in (root / "mocap").glob("*") if p.suffix.lower() in (".csv", ".c3d")) \
        if (root / "mocap").is_dir() else []
    if len(found) != 1:
        raise Pop3dError(f"{root / 'mocap'}: expected one mo-cap export (.csv or .c3d), found {len(found)}")
    clicks = Path(clicks) if clicks else (root / "marker_clicks.csv")
    cams = sorted(videos, key=lambda c: int(re.sub(r"\D", "", c)))
    return RawTrial(root, cams, videos, boards, found[0], clicks if clicks.exists() else None)


def raw_trial_from(videos, board_root, mocap, clicks=None, boards: dict | None = None) -> RawTrial:
    """A RawTrial from inputs chosen one by one: recording videos (named by camera), a folder of board
    views with one ``CamN/`` per camera (or ``boards``: camera -> folder or video), the mo-cap file and
    the clicks CSV (optional)."""
    found = {}
    for v in map(Path, videos):
        cam = _camera_of(v)
        if cam is None or not v.is_file():
            raise Pop3dError(f"{v}: not a video named by its camera (e.g. T-Cam1.mp4)")
        if cam in found:
            raise Pop3dError(f"two videos for {cam} ({found[cam].name}, {v.name})")
        found[cam] = v
    if not found:
        raise Pop3dError("no recording videos chosen")
    boards = {cam: Path(boards[cam]) if boards and cam in boards else Path(board_root) / cam for cam in found}
    for cam, d in boards.items():
        if not d.exists():
            raise Pop3dError(f"{d}: no board views for {cam} (a {cam}/ folder with images or a video)")
    mocap = Path(mocap)
    if not mocap.is_file():
        raise Pop3dError(f"{mocap}: no such mo-cap file")
    clicks = Path(clicks) if clicks else None
    if clicks is not None and not clicks.is_file():
        raise Pop3dError(f"{clicks}: no such clicks file")
    cams = sorted(found, key=lambda c: int(re.sub(r"\D", "", c)))
    return RawTrial(mocap.parent, cams, found, boards, mocap, clicks)


def read_clicks(path) -> dict[str, list[tuple]]:
    """``camera -> [(frame, subject, marker, x, y), ...]`` from a clicks CSV.

    Raises FormatError naming the line and column of a bad value.
    """
    path = Path(path)
    try:
        rows = list(csv.reader(path.open(newline="")))
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    if not rows or [c.strip() for c in rows[0]] != CLICK_COLUMNS:
        raise FormatError(path, "the header must be " + ",".join(CLICK_COLUMNS), line=1)
    out: dict[str, list[tuple]] = {}
    for i, r in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in r):
            continue
        if len(r) != 6:
            raise FormatError(path, f"expected 6 fields, got {len(r)}", line=i)
        cam = check_name(r[0].strip(), "camera", path, line=i, column="camera")
        try:
            frame = int(r[1])
        except ValueError:
            raise FormatError(path, f"frame {r[1]!r} is not a whole number", line=i, column="frame") from None
        try:
            x, y = float(r[4]), float(r[5])
        except ValueError:
            raise FormatError(path, "x, y must be numbers (px)", line=i, column="x") from None
        if frame < 0:
            raise FormatError(path, f"frame {frame} is negative", line=i, column="frame")
        out.setdefault(cam, []).append((frame, r[2].strip(), r[3].strip(), x, y))
    return out
