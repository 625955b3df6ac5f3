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
from ..names import check_name, inside_root
from .boxes import CropWindow, boxes_to_crops, crop_windows, points_to_crops

__all__ = ["CropSettings", "ImageRecord", "Instance", "TableInstance", "RecordTable", "build_records", "build_table",
           "check_file_names", "write_image_index"]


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


class TableInstance(Instance):
    """An :class:`Instance` read from row ``j`` of a :class:`RecordTable`'s instance arrays.

    Its keypoints, visibility and box are views made when asked: about 60 bytes an
    instance instead of about 470 for an Instance holding three views (0.6 GB at
    36,000 frames x 4 cameras x 10 birds). Read-only, like the table's rows.
    """

    __slots__ = ("_table", "_j", "_bird")

    def __init__(self, table: "RecordTable", j: int, bird: str):
        self._table, self._j, self._bird = table, j, bird

    @property
    def bird(self) -> str:  # type: ignore[override]
        return self._bird

    @property
    def bird_index(self) -> int:  # type: ignore[override]
        return int(self._table.inst_bird[self._j])

    @property
    def keypoints(self) -> np.ndarray:  # type: ignore[override]
        return self._table.keypoints[self._j]

    @property
    def visibility(self) -> np.ndarray:  # type: ignore[override]
        return self._table.visibility[self._j]

    @property
    def bbox(self) -> np.ndarray:  # type: ignore[override]
        return self._table.bbox[self._j]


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


@dataclass
class RecordTable:
    """Every exported image and bird instance as arrays (N images, M instances).

    The array form of the list of :class:`ImageRecord` (which :meth:`records` makes);
    label writers that stream (COCO) read it directly, without an object per instance.

    Attributes
    ----------
    sources : list of ExportSource
    split : (N,) object, split names
    source, camera, row, frame : (N,) int64
        Source index, camera index, row in the source, video frame number.
    width, height : (N,) int64, px of the written image
    window : (N, 4) int64
        Crop x0, y0, side, out (source px); -1 for full frames.
    bird : (N,) int64, the crop's bird index (-1 for full frames)
    inst_image, inst_bird : (M,) int64
        Image index and bird index of every instance, sorted by image then bird.
    keypoints : (M, K, 2) float64, image px; NaN where visibility is 0
    visibility : (M, K) int64, 0 / 1 / 2
    bbox : (M, 4) float64, x, y, w, h, edge coordinates of the image
    starts : (N + 1,) int64, instances of image i are ``starts[i]:starts[i + 1]``
    file_names : list of str, (N,) paths relative to the export folder ("" until named)
    """

    sources: list
    split: np.ndarray
    source: np.ndarray
    camera: np.ndarray
    row: np.ndarray
    frame: np.ndarray
    width: np.ndarray
    height: np.ndarray
    window: np.ndarray
    bird: np.ndarray
    inst_image: np.ndarray
    inst_bird: np.ndarray
    keypoints: np.ndarray
    visibility: np.ndarray
    bbox: np.ndarray
    starts: np.ndarray
    file_names: list = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.source.size)

    def names(self, kind: str) -> list[str]:
        """(N,) sequence or camera names of the images, or (M,) bird IDs of the instances."""
        if kind == "sequence":
            table = [s.name for s in self.sources]
            return [table[i] for i in self.source.tolist()]
        if kind == "camera":
            tables = [s.camera_names for s in self.sources]
            return [tables[s][c] for s, c in zip(self.source.tolist(), self.camera.tolist())]
        tables = [s.birds for s in self.sources]
        src = self.source[self.inst_image]
        return [tables[s][b] for s, b in zip(src.tolist(), self.inst_bird.tolist())]

    def records(self, lo: int = 0, hi: int | None = None) -> list[ImageRecord]:
        """:class:`ImageRecord` objects of images ``lo:hi`` (all by default)."""
        hi = len(self) if hi is None else hi
        return [self._record(i) for i in range(lo, hi)]

    def _record(self, i: int) -> ImageRecord:
        si, c = int(self.source[i]), int(self.camera[i])
        src = self.sources[si]
        win = CropWindow(*(int(v) for v in self.window[i])) if self.window[i, 2] > 0 else None
        rec = ImageRecord(i, str(self.split[i]), src.name, src.camera_names[c], si, c,
                          int(self.row[i]), int(self.frame[i]), int(self.width[i]),
                          int(self.height[i]), win)
        birds = self.inst_bird[self.starts[i]:self.starts[i + 1]].tolist()
        rec.instances = [TableInstance(self, j, src.birds[b])
                         for j, b in enumerate(birds, start=int(self.starts[i]))]
        if self.file_names:
            rec.file_name = self.file_names[i]
        return rec


def build_records(selection, crop: CropSettings | None = None) -> list[ImageRecord]:
    """Image records of a selection (see :func:`build_table`; one object per image and bird).

    Returns
    -------
    list of ImageRecord, in image-table order; each record's instances in bird order.
    """
    return build_table(selection, crop).records()


def build_table(selection, crop: CropSettings | None = None) -> RecordTable:
    """The images and instances of a selection, mapped into their images (vectorised).

    Parameters
    ----------
    selection : Selection
    crop : CropSettings, optional
        Used when the selection is in crop mode.

    Returns
    -------
    RecordTable, in image-table order; each image's instances in bird order.
    """
    crop = crop or CropSettings()
    im, inst = selection.images, selection.instances
    order = np.lexsort((inst["bird"], inst["image"]))
    ii, bb = inst["image"][order], inst["bird"][order]
    kp, vis, box = _gather(selection, ii, bb)
    n_img = im["source"].size
    windows = np.full((n_img, 4), -1, dtype=np.int64)
    if (im["bird"] >= 0).any():
        _into_crops(im["bird"], ii, bb, kp, vis, box, windows, crop)
    src_i, cam_i, row_i = (np.asarray(im[k], dtype=np.int64) for k in ("source", "camera", "row"))
    frames, width, height = _frames_and_sizes(selection.sources, src_i, cam_i, row_i)
    crop_img = windows[:, 2] > 0
    width = np.where(crop_img, windows[:, 3], width)
    height = np.where(crop_img, windows[:, 3], height)
    return RecordTable(list(selection.sources), np.asarray(im["split"], dtype=object), src_i, cam_i,
                       row_i, frames, width, height, windows, np.asarray(im["bird"], dtype=np.int64),
                       ii.astype(np.int64), bb.astype(np.int64), kp, vis, box,
                       np.searchsorted(ii, np.arange(n_img + 1)).astype(np.int64))


def _into_crops(crop_bird, ii, bb, kp, vis, box, windows, crop: CropSettings) -> None:
    """Cut the crop windows (N, 4) of crop images and map their instances into them, in place.

    Keypoints that fall outside their crop become not labelled (v = 0, NaN).
    """
    is_crop = crop_bird >= 0
    own = np.full((windows.shape[0], 4), np.nan)
    mine = bb == crop_bird[ii]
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


def _frames_and_sizes(sources, src_i, cam_i, row_i):
    """(N,) video frame numbers and full-frame widths and heights of the images."""
    frames = np.zeros(src_i.size, dtype=np.int64)
    width = np.zeros(src_i.size, dtype=np.int64)
    height = np.zeros(src_i.size, dtype=np.int64)
    for si, src in enumerate(sources):
        m = src_i == si
        frames[m] = np.asarray(src.frames, dtype=np.int64)[row_i[m]]
        sizes = np.asarray(src.image_sizes, dtype=np.int64)
        width[m], height[m] = sizes[cam_i[m], 0], sizes[cam_i[m], 1]
    return frames, width, height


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


def check_file_names(out, table: RecordTable) -> None:
    """Refuse image names that are unsafe or would lie outside ``out`` (before writing).

    The checks of :func:`pop3d.export.run._safe_name` on every image, done once per
    distinct name and folder: sequence, camera and bird names pass
    :func:`pop3d.names.check_name`, each folder resolves inside ``out``, and a file that
    already exists there as a symbolic link must not point out of it.
    """
    for name in set(table.names("sequence")):
        check_name(name, "sequence")
    for name in set(table.names("camera")):
        check_name(name, "camera")
    for name in set(table.names("bird")):
        check_name(name, "bird")
    folders: dict[str, list[str]] = {}
    for rel in table.file_names:
        head, _, tail = rel.rpartition("/")
        folders.setdefault(head, []).append(tail)
    for head, files in folders.items():
        folder = inside_root(out, head) if head else Path(out)
        if not folder.is_dir():
            continue
        for f in files:
            if (folder / f).is_symlink():
                inside_root(out, f"{head}/{f}" if head else f)


def write_image_index(records, out) -> Path:
    """Write ``images.csv``: where every exported image comes from.

    Columns ``file, split, sequence, camera, frame, bird, crop_x0, crop_y0, crop_side,
    crop_out`` (crop columns empty for full frames; ``bird`` empty for full frames).
    Source px = (image px + 0.5) * crop_side / crop_out - 0.5 + crop_x0 (same for y).

    Parameters
    ----------
    records : RecordTable, or list of ImageRecord
    out : Path, export folder
    """
    rows = _table_rows(records) if isinstance(records, RecordTable) else _record_rows(records)
    lines = ["file,split,sequence,camera,frame,bird,crop_x0,crop_y0,crop_side,crop_out", *rows]
    return write_text(Path(out) / "images.csv", "\n".join(lines) + "\n")


def _record_rows(records):
    for r in records:
        crop = r.window.as_list() if r.window else ["", "", "", ""]
        bird = r.instances[0].bird if r.window and r.instances else ""
        yield ",".join(str(v) for v in [r.file_name, r.split, r.sequence, r.camera, r.frame, bird,
                                        *crop])


def _table_rows(t: RecordTable):
    """The CSV lines of :func:`_record_rows`, from the arrays."""
    birds = t.names("bird")
    first = t.starts[:-1]
    has = (t.window[:, 2] > 0) & (t.starts[1:] > first)
    crop_bird = [birds[j] if h else "" for j, h in zip(first.tolist(), has.tolist())]
    windows = [f"{w[0]},{w[1]},{w[2]},{w[3]}" if w[2] > 0 else ",,," for w in t.window.tolist()]
    for fn, sp, sq, cm, fr, bd, win in zip(t.file_names, t.split.tolist(), t.names("sequence"),
                                           t.names("camera"), t.frame.tolist(), crop_bird, windows):
        yield f"{fn},{sp},{sq},{cm},{fr},{bd},{win}"
