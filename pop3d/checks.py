"""Consistency checks of a loaded sequence (used by ``pop3d info``).

Each check returns human-readable problems; none modifies the data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import FormatError
from .io.calibration import read_sidecar
from .io.layout import sequence_files
from .sequence import Sequence
from .video.probe import probe_video

__all__ = ["check_sequence", "reprojection_consistency", "check_video", "check_videos",
           "check_image_sizes", "check_table_rows", "count_rows"]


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


def check_video(path: str | Path) -> tuple[str | None, tuple[int, int] | None, int]:
    """Whether a video can be used: (problem or None, (W, H) px or None, frames in its header).

    Zero-byte files, files that are not videos and truncated MP4s are found without
    decoding (:func:`pop3d.video.index.check_container`), then the header is opened
    (:func:`pop3d.video.probe.probe_video`).
    """
    path = Path(path)
    try:
        info = probe_video(path)
    except FormatError as exc:
        return f"{path.name}: {str(exc).split(': ', 1)[-1]}", None, 0
    return None, info.size, info.n_frames


def _probe_videos(seq: Sequence) -> list:
    """:func:`check_video` of each camera's video ((None, None, 0) where there is none)."""
    return [check_video(p) if p is not None and Path(p).exists() else (None, None, 0)
            for p in seq.video_paths]


def check_videos(seq: Sequence, probes=None) -> list[str]:
    """Problems of the sequence's videos: unreadable, truncated, or shorter than the tables."""
    problems: list[str] = []
    probes = _probe_videos(seq) if probes is None else probes
    for ci, (path, (problem, _, frames)) in enumerate(zip(seq.video_paths, probes)):
        if problem:
            problems.append(problem)
            continue
        if path is None:  # no video for this camera (probed as (None, None, 0))
            continue
        rows = seq.frame_counts[ci] if ci < len(seq.frame_counts) else 0
        if frames and rows > frames:
            problems.append(f"{Path(path).name}: {frames} frames, but the Keypoint2D table has "
                            f"{rows} rows")
    return problems


def check_image_sizes(seq: Sequence, probes=None) -> list[str]:
    """Videos whose resolution differs from the size their calibration was made for.

    The calibration's size is pop3d's sidecar ``image_size`` where present; in any case
    the principal point must lie near the image centre (it does not when K belongs to
    another resolution: keypoints would be drawn in the wrong frame).
    """
    problems = []
    try:
        sizes = (read_sidecar(seq.path).get("image_size") or {}) if seq.path else {}
    except Exception:  # noqa: BLE001 - the reader reports a broken sidecar
        sizes = {}
    probes = _probe_videos(seq) if probes is None else probes
    for cam, (_, video, _) in zip(seq.cameras, probes):
        if video is None:
            continue
        want = sizes.get(cam.name) if isinstance(sizes, dict) else None
        if isinstance(want, list) and len(want) == 2 and tuple(want) != video:
            problems.append(f"{cam.name}: video is {video[0]}x{video[1]} px but the calibration is "
                            f"for {want[0]}x{want[1]} px (rescale the calibration or the video)")
            continue
        cx, cy = cam.K[0, 2], cam.K[1, 2]
        if abs(cx - video[0] / 2) > 0.2 * video[0] or abs(cy - video[1] / 2) > 0.2 * video[1]:
            problems.append(f"{cam.name}: principal point ({cx:.0f}, {cy:.0f}) px is far from the "
                            f"centre of the {video[0]}x{video[1]} video: the calibration is "
                            "probably for another resolution")
    return problems


def check_table_rows(seq: Sequence) -> list[str]:
    """Annotation tables of every camera that hold fewer rows than the sequence has frames.

    The reader reads one camera's Keypoint3D (3D is stored once); this counts the rows
    of the others' too, without parsing them.
    """
    problems: list[str] = []
    if seq.path is None:
        return problems
    for cam in seq.cameras:
        f = sequence_files(seq.path, seq.name, cam.name)
        for key in ("keypoint3d", "bbox"):
            if not f[key].exists():
                continue
            rows = count_rows(f[key])
            if rows < seq.n_frames:
                what = "header only, no rows" if rows == 0 else f"{rows} rows"
                msg = f"{f[key].name}: {what} for {seq.n_frames} video frames"
                if not any(p.startswith(msg) for p in seq.problems):
                    problems.append(msg)
    return problems


def count_rows(path: str | Path) -> int:
    """Data lines of a CSV (lines after the header, a last line without ``\\n`` counted)."""
    n, last = 0, b"\n"
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            n += chunk.count(b"\n")
            last = chunk[-1:]
    if last != b"\n":
        n += 1
    return max(n - 1, 0)


def check_sequence(seq: Sequence) -> list[str]:
    """Problems found in a sequence beyond those the reader already reported."""
    probes = _probe_videos(seq)
    problems: list[str] = (check_videos(seq, probes) + check_image_sizes(seq, probes)
                           + check_table_rows(seq))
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
