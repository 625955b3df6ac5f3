"""Per-image records: what every format writer writes, in image coordinates.

:func:`build_records` turns a :class:`~pop3d.export.select.Selection` into
one :class:`ImageRecord` per exported image, with keypoints, visibility and
boxes already mapped into the image (full frame, or crop + scale), and the crop
window kept so a reader can undo it (:func:`pop3d.export.boxes.from_crop`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .boxes import CropWindow, box_to_crop, crop_window, to_crop

__all__ = ["Instance", "ImageRecord", "CropSettings", "build_records"]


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
    """Image records of a selection.

    Parameters
    ----------
    selection : Selection
    crop : CropSettings, optional
        Used when the selection is in crop mode.

    Returns
    -------
    list of ImageRecord, in image-table order.
    """
    crop = crop or CropSettings()
    im, inst = selection.images, selection.instances
    order = np.argsort(inst["image"], kind="stable")
    starts = np.searchsorted(inst["image"][order], np.arange(im["source"].size + 1))
    out = []
    for i in range(im["source"].size):
        si, c, r, b = (int(im[k][i]) for k in ("source", "camera", "row", "bird"))
        src = selection.sources[si]
        lab = selection.labelled[si][c, r]                             # (B, K)
        box = selection.boxes[si][c, r]                                # (B, 4)
        w, h = (int(v) for v in src.image_sizes[c])
        window = crop_window(box[b], crop.margin, crop.size) if b >= 0 else None
        if window is not None:
            w = h = window.out
        rec = ImageRecord(i, str(im["split"][i]), src.name, src.camera_names[c], si, c, r,
                          int(src.frames[r]), w, h, window)
        for j in order[starts[i]:starts[i + 1]]:
            bi = int(inst["bird"][j])
            rec.instances.append(_instance(src, c, r, bi, lab[bi], box[bi], window))
        out.append(rec)
    return out


def _instance(src, c, r, bi, lab, box, window) -> Instance:
    """Keypoints, visibility and box of bird ``bi`` in one image."""
    kp = np.where(lab[:, None], src.points2d[c, r, bi], np.nan)
    vis = np.where(lab, src.visibility[c, r, bi], 0).astype(np.int64)
    if window is not None:
        kp = to_crop(kp, window)
        inside = (kp >= -0.5).all(-1) & (kp <= window.out - 0.5).all(-1)
        vis = np.where(inside, vis, 0)
        kp = np.where(vis[:, None] > 0, kp, np.nan)
        box = box_to_crop(box, window)
    return Instance(src.birds[bi], bi, kp, vis, np.asarray(box, dtype=np.float64))
