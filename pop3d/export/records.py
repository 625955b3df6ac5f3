"""Per-image records: what every format writer writes, in image coordinates.

:func:`build_records` turns a :class:`~pop3d.export.select.Selection` into
one :class:`ImageRecord` per exported image, with keypoints, visibility and
boxes already mapped into the image (full frame, or crop + scale), and the crop
window kept so a reader can undo it (:func:`pop3d.export.boxes.from_crop`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import write_text
from .boxes import CropWindow, boxes_to_crops, crop_windows, points_to_crops

__all__ = ["Instance", "ImageRecord", "CropSettings", "build_records", "write_image_index"]


@dataclass(frozen=True)
class CropSettings:
    """How crops are cut.

    Attributes
    ----------
    margin : float
        Extra side length around the box, as a fraction of its larger side.
    size : int or None
        Output side in px (None = source resolution).
    """

    margin: float = 0.25
    size: int | None = 256


@dataclass
class Instance:
    """One bird in one image.

    Attributes
    ----------
    bird : str
        Bird ID.
    bird_index : int
        Index into the source's birds.
    keypoints : (K, 2) float64
        Image px (OpenCV centres); NaN where visibility is 0.
    visibility : (K,) int
        0 not labelled, 1 occluded, 2 visible.
    bbox : (4,) float64
        x, y, w, h, edge coordinates of the image.
    """

    bird: str
    bird_index: int
    keypoints: np.ndarray
    visibility: np.ndarray
    bbox: np.ndarray


@dataclass
class ImageRecord:
    """One exported image.

    Attributes
    ----------
    index : int
        Position in the selection's image table.
    split, sequence, camera : str
    source, camera_index, row, frame : int
        Source index, camera index, row in the source, video frame number.
    width, height : int
        Size of the written image in px.
    window : CropWindow or None
        Crop of the source frame (None for a full frame).
    instances : list of Instance
    file_name : str
        Path relative to the export folder (set by the format writer).
    """

    index: int
    split: str
    sequence: str
    camera: str
    source: int
    camera_index: int
    row: int
    frame: int
    width: int
    height: int
    window: CropWindow | None
    instances: list = field(default_factory=list)
    file_name: str = ""


def build_records(selection, crop: CropSettings | None = None) -> list[ImageRecord]:
    """Image records of a selection (vectorised over instances).

    Parameters
    ----------
    selection : Selection
    crop : CropSettings, optional
        Used when the selection is in crop mode.

    Returns
    -------
    list of ImageRecord, in image-table order; each record's instances in bird order.
    """
    crop = crop or CropSettings()
    im, inst = selection.images, selection.instances
    order = np.lexsort((inst["bird"], inst["image"]))
    ii, bb = inst["image"][order], inst["bird"][order]
    kp, vis, box = _gather(selection, ii, bb)
    n_img = im["source"].size
    windows = np.full((n_img, 4), -1, dtype=np.int64)
    is_crop = im["bird"] >= 0
    if is_crop.any():
        own = np.full((n_img, 4), np.nan)
        mine = bb == im["bird"][ii]
        own[ii[mine]] = box[mine]
        windows[is_crop] = crop_windows(own[is_crop], crop.margin, crop.size)
        inst_crop = is_crop[ii]
        w = windows[ii[inst_crop]]
        k = points_to_crops(kp[inst_crop], w)
        out = w[:, 3, None, None] - 0.5
        inside = ((k >= -0.5) & (k <= out)).all(-1)
        vis[inst_crop] = np.where(inside, vis[inst_crop], 0)
        kp[inst_crop] = np.where(vis[inst_crop][..., None] > 0, k, np.nan)
        box[inst_crop] = boxes_to_crops(box[inst_crop], w)
    starts = np.searchsorted(ii, np.arange(n_img + 1))
    return [_record(selection, i, windows[i], kp, vis, box, bb, starts[i], starts[i + 1])
            for i in range(n_img)]


def _gather(selection, ii, bb):
    """Keypoints (M, K, 2), visibility (M, K) and boxes (M, 4) of every instance, source px."""
    im = selection.images
    K = len(selection.sources[0].keypoint_names)
    M = ii.size
    kp = np.full((M, K, 2), np.nan)
    vis = np.zeros((M, K), dtype=np.int64)
    box = np.full((M, 4), np.nan)
    src_of = im["source"][ii]
    for si, src in enumerate(selection.sources):
        m = src_of == si
        c, r, b = im["camera"][ii[m]], im["row"][ii[m]], bb[m]
        lab = selection.labelled[si][c, r, b]
        kp[m] = np.where(lab[..., None], src.points2d[c, r, b], np.nan)
        vis[m] = np.where(lab, src.visibility[c, r, b], 0)
        box[m] = selection.boxes[si][c, r, b]
    return kp, vis, box


def _record(selection, i, window, kp, vis, box, bb, lo, hi) -> ImageRecord:
    im = selection.images
    si, c, r = int(im["source"][i]), int(im["camera"][i]), int(im["row"][i])
    src = selection.sources[si]
    win = CropWindow(*(int(v) for v in window)) if window[2] > 0 else None
    w, h = (win.out, win.out) if win else (int(src.image_sizes[c, 0]), int(src.image_sizes[c, 1]))
    rec = ImageRecord(i, str(im["split"][i]), src.name, src.camera_names[c], si, c, r,
                      int(src.frames[r]), w, h, win)
    rec.instances = [Instance(src.birds[int(bb[j])], int(bb[j]), kp[j], vis[j], box[j])
                     for j in range(lo, hi)]
    return rec


def write_image_index(records, out) -> Path:
    """Write ``images.csv``: where every exported image comes from.

    Columns ``file, split, sequence, camera, frame, bird, crop_x0, crop_y0, crop_side,
    crop_out`` (crop columns empty for full frames; ``bird`` empty for full frames).
    Source px = (image px + 0.5) * crop_side / crop_out - 0.5 + crop_x0 (same for y).
    """
    lines = ["file,split,sequence,camera,frame,bird,crop_x0,crop_y0,crop_side,crop_out"]
    for r in records:
        crop = r.window.as_list() if r.window else ["", "", "", ""]
        bird = r.instances[0].bird if r.window and r.instances else ""
        lines.append(",".join(str(v) for v in [r.file_name, r.split, r.sequence, r.camera,
                                                r.frame, bird, *crop]))
    return write_text(Path(out) / "images.csv", "\n".join(lines) + "\n")
