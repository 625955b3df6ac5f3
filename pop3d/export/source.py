"""What an export reads: one sequence's keypoints, visibility, cameras and QA marks.

:class:`ExportSource` is the export's own view of a sequence: keypoints only
(markers dropped), in annotation order, with per-camera visibility codes and
the masks the selection rules need. :func:`build_source` derives it from plain
arrays (tests, synthetic data); :func:`pop3d.export.loading.load_source` reads it
from a sequence folder.

Visibility codes follow COCO: 0 = not labelled (missing, or outside the image),
1 = labelled but occluded, 2 = labelled and visible.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .occlusion import estimate_occlusion

__all__ = [
    "VIS_MISSING",
    "VIS_OCCLUDED",
    "VIS_VISIBLE",
    "ExportSource",
    "build_source",
    "in_image_mask",
]

VIS_MISSING, VIS_OCCLUDED, VIS_VISIBLE = 0, 1, 2


@dataclass
class ExportSource:
    """One sequence, as the exporters see it.

    Attributes
    ----------
    name : str
        Sequence (trial) name, e.g. ``Sequence1_n01_01072022``.
    species : pop3d.species.Species
        Body plan (keypoint names, skeleton, flip pairs).
    birds : tuple of str
        (B,) bird IDs in ``Subjects`` order.
    camera_names : tuple of str
        (C,) ``Cam1`` ...
    image_sizes : (C, 2) int
        Video frame width and height in px.
    frames : (F,) int
        Video frame number of each row (0-based, display order).
    points2d : (C, F, B, K, 2) float64
        Keypoints in px (OpenCV convention); NaN = missing.
    visibility : (C, F, B, K) int8
        0 missing / outside the image, 1 occluded, 2 visible.
    partial : (C, F, B) bool
        The bird is in the image but some of its keypoints are outside it.
    gap : (F, B) bool
        Some keypoint of the bird has no 3D position (mo-cap gap); keypoints that have
        no position in any frame (never defined) do not count.
    points3d : (F, B, K, 3) float64 or None
        World mm; NaN = missing.
    cameras : list of pop3d.camera.Camera or None
        (C,) calibration, when known.
    video_paths : list of Path or None
        (C,) video of each camera.
    flagged : (F,) bool
        Frames flagged in QA (``QA/flags.csv``).
    rejected : (F, B, K) bool
        Keypoints with a rejecting QA verdict (``QA/verdicts.csv``).
    path : Path or None
        Sequence folder.
    recording : str or None
        Identifier of the original recording (metadata ``ViconTrial``); sequences
        cut from one recording share it (used by the leakage check).
    visibility_source : str
        ``"ground-truth"``, ``"estimated"`` or ``"in-image"`` (no 3D to reason with).
    inputs : list of Path
        Files read, for the manifest.
    sequence : pop3d.sequence.Sequence or None
        The sequence read (needed by the 3D-POP layout writer).
    layout_on_disk : bool
        ``sequence`` was read without its filtered 2D and boxes: the 3D-POP layout writer
        reads them from its published files, one camera at a time.
    keypoint_source : str
        ``"propagated"`` (workspace), ``"published"`` or ``"arrays"``.
    uncertain : (B, K) bool or None
        Keypoints whose template is marked uncertain (``Data/<trial>.template_status.csv``).
    status_file : Path or None
        That file, when the sequence has one.
    """

    name: str
    species: object
    birds: tuple[str, ...]
    camera_names: tuple[str, ...]
    image_sizes: np.ndarray
    frames: np.ndarray
    points2d: np.ndarray
    visibility: np.ndarray
    partial: np.ndarray
    gap: np.ndarray
    points3d: np.ndarray | None = None
    cameras: list | None = None
    video_paths: list | None = None
    flagged: np.ndarray | None = None
    rejected: np.ndarray | None = None
    path: Path | None = None
    recording: str | None = None
    visibility_source: str = "in-image"
    inputs: list = field(default_factory=list)
    sequence: object = None
    layout_on_disk: bool = False
    keypoint_source: str = "arrays"
    uncertain: np.ndarray | None = None
    status_file: Path | None = None

    @property
    def n_frames(self) -> int:
        """F, rows (video frames) of the sequence."""
        return int(self.frames.shape[0])

    @property
    def keypoint_names(self) -> tuple[str, ...]:
        """(K,) keypoint names in annotation order."""
        return tuple(self.species.keypoint_names)

    def frame_row(self, frames) -> np.ndarray:
        """Row index of video frame numbers, (N,) int -> (N,) int; -1 if absent."""
        frames = np.asarray(frames, dtype=np.int64)
        order = np.argsort(self.frames)
        pos = np.searchsorted(self.frames[order], frames)
        pos = np.clip(pos, 0, len(order) - 1)
        rows = order[pos]
        return np.where(self.frames[rows] == frames, rows, -1)


def in_image_mask(points2d, image_sizes) -> np.ndarray:
    """Which points lie inside their image.

    Parameters
    ----------
    points2d : (C, ..., 2) float, px (OpenCV: the image spans [-0.5, W-0.5]).
    image_sizes : (C, 2) int, (W, H) px.

    Returns
    -------
    (C, ...) bool; False for NaN.
    """
    p = np.asarray(points2d, dtype=np.float64)
    size = np.asarray(image_sizes, dtype=np.float64).reshape((-1,) + (1,) * (p.ndim - 2) + (2,))
    with np.errstate(invalid="ignore"):
        inside = (p >= -0.5) & (p <= size - 0.5)
    return inside.all(axis=-1)


def build_source(name, species, birds, camera_names, image_sizes, points2d, points3d=None,
                 cameras=None, visibility=None, frames=None, points3d_all=None,
                 **extra) -> ExportSource:
    """Make an :class:`ExportSource` from arrays, deriving visibility and masks.

    Parameters
    ----------
    name : str
    species : pop3d.species.Species
    birds : sequence of str, (B,)
    camera_names : sequence of str, (C,)
    image_sizes : (C, 2) int, (W, H) px
    points2d : (C, F, B, K, 2) or (C, F, B, P, 2) float, px; NaN = missing.
        With P (all points) the keypoints are picked by ``species.keypoint_point_index``.
    points3d : (F, B, K, 3) or (F, B, P, 3) float, world mm, optional.
    cameras : list of Camera, optional
        Needed for occlusion estimation and the partly-outside test from 3D.
    visibility : (C, F, B, K) int, optional
        Known (ground-truth) visibility; points outside the image are forced to 0.
    frames : (F,) int, optional
        Video frame numbers (default 0..F-1).
    points3d_all : (F, B, P, 3) float, optional
        All points (markers too), for the occluder ellipsoids.
    **extra
        Other :class:`ExportSource` fields (video_paths, flagged, rejected, path, ...).

    Returns
    -------
    ExportSource
    """
    K = len(species.keypoint_names)
    kidx = np.asarray(species.keypoint_point_index)
    p2 = _keypoints(np.asarray(points2d, dtype=np.float64), K, kidx)
    p3_all = None
    if points3d is not None:
        p3_raw = np.asarray(points3d, dtype=np.float64)
        if p3_raw.shape[-2] != K:
            p3_all = p3_raw
        p3 = _keypoints(p3_raw, K, kidx)
    else:
        p3 = None
    if points3d_all is not None:
        p3_all = np.asarray(points3d_all, dtype=np.float64)
    C, F, B = p2.shape[:3]
    sizes = np.asarray(image_sizes, dtype=np.int64).reshape(C, 2)
    inside = in_image_mask(p2, sizes)
    p2 = np.where(inside[..., None], p2, np.nan)
    vis_src = "in-image"
    if visibility is not None:
        vis = np.where(inside, np.asarray(visibility, dtype=np.int8), VIS_MISSING).astype(np.int8)
        vis_src = "ground-truth"
    elif p3 is not None and cameras is not None:
        occ = estimate_occlusion(cameras, p3, species, p3_all)
        vis = np.where(inside, np.where(occ, VIS_OCCLUDED, VIS_VISIBLE), VIS_MISSING)
        vis = vis.astype(np.int8)
        vis_src = "estimated"
    else:
        vis = np.where(inside, VIS_VISIBLE, VIS_MISSING).astype(np.int8)
    partial = _partial(p2, inside, p3, cameras)
    if p3 is not None:
        # A keypoint with no position in any frame was never defined (e.g. its template
        # was refused as too uncertain): it is exported as absent (v = 0), not as a gap
        # that would exclude every frame of the bird.
        missing = np.isnan(p3).any(axis=-1)
        defined = ~missing.all(axis=0)
        gap = (missing & defined[None]).any(axis=-1)
    else:
        gap = (~inside.any(axis=0)).any(axis=-1) & inside.any(axis=(0, 3))
    frames = np.arange(F) if frames is None else np.asarray(frames, dtype=np.int64)
    extra.setdefault("flagged", np.zeros(F, dtype=bool))
    extra.setdefault("rejected", np.zeros((F, B, K), dtype=bool))
    return ExportSource(name=name, species=species, birds=tuple(birds),
                        camera_names=tuple(camera_names), image_sizes=sizes, frames=frames,
                        points2d=p2, visibility=vis, partial=partial, gap=gap, points3d=p3,
                        cameras=cameras, visibility_source=vis_src, **extra)


def _keypoints(arr: np.ndarray, K: int, kidx: np.ndarray) -> np.ndarray:
    """Pick the K keypoints out of P points along axis -2 (no-op when already K)."""
    if arr.shape[-2] == K:
        return arr.copy()
    return arr[..., kidx, :]


def _partial(p2, inside, p3, cameras) -> np.ndarray:
    """(C, F, B) bool: bird partly in the image (some keypoints in, some out)."""
    some_in = inside.any(axis=-1)
    if p3 is not None and cameras is not None:
        from ..lens import project

        valid = ~np.isnan(p3).any(axis=-1)                              # (F, B, K)
        out = []
        for cam in cameras:
            proj, z = project(cam.lens, p3)                             # px, depth mm (once)
            ok = in_image_mask(proj[None], np.asarray([cam.size]))[0] & (z > 1.0)
            out.append((valid & ~ok).any(axis=-1))
        return some_in & np.stack(out)
    # Without 3D: a keypoint missing in this view but present in another view.
    seen_elsewhere = inside.any(axis=0, keepdims=True)
    return some_in & (seen_elsewhere & ~inside).any(axis=-1)
