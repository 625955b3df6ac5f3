"""YOLO detection and YOLO-pose (Ultralytics layout).

Layout::

    data.yaml
    images/<split>/<sequence>/<camera>/F<frame>[_<bird>].<ext>
    labels/<split>/<sequence>/<camera>/F<frame>[_<bird>].txt

One line per bird: ``class cx cy w h`` (box centre and size divided by the image
width / height, edge coordinates), followed for ``yolo-pose`` by ``x y v`` per
keypoint with ``x / W``, ``y / H`` (keypoints in OpenCV pixel centres, as
Ultralytics' own COCO converter writes them) and ``v`` 0/1/2; a keypoint with
``v = 0`` is written ``0 0 0``. ``data.yaml`` gives ``kpt_shape: [K, 3]`` and
``flip_idx`` (the mirror of each keypoint for horizontal-flip augmentation).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from ..atomic import write_text
from .coco import coco_image_name

__all__ = ["yolo_image_name", "label_path", "yolo_lines", "table_lines", "write_yolo", "read_yolo_labels",
           "flip_index"]


def yolo_image_name(rec, ext: str = "jpg") -> str:
    """Relative image path (same tree as COCO, under ``images/``)."""
    return coco_image_name(rec, ext)


def label_path(image_name: str) -> str:
    """``images/.../x.jpg`` -> ``labels/.../x.txt``."""
    p = Path(image_name)
    return str(Path("labels", *p.parts[1:]).with_suffix(".txt"))


def flip_index(species) -> list[int]:
    """(K,) index of each keypoint's left/right mirror (itself if none)."""
    names = list(species.keypoint_names)
    idx = list(range(len(names)))
    for a, b in species.flip_pairs:
        if a in names and b in names:
            i, j = names.index(a), names.index(b)
            idx[i], idx[j] = j, i
    return idx


def yolo_lines(rec, pose: bool) -> list[str]:
    """Label lines of one image record."""
    w, h = float(rec.width), float(rec.height)
    lines = []
    for inst in rec.instances:
        x, y, bw, bh = inst.bbox
        vals = [(x + bw / 2) / w, (y + bh / 2) / h, bw / w, bh / h]
        parts = ["0"] + [f"{v:.8f}" for v in vals]
        if pose:
            for (px, py), v in zip(inst.keypoints, inst.visibility):
                if v > 0:
                    parts += [f"{px / w:.8f}", f"{py / h:.8f}", str(int(v))]
                else:
                    parts += ["0", "0", "0"]
        lines.append(" ".join(parts))
    return lines


def table_lines(table, i: int, pose: bool) -> list[str]:
    """:func:`yolo_lines` of image ``i`` of a RecordTable, from its arrays (no record objects)."""
    w, h = float(table.width[i]), float(table.height[i])
    lines = []
    for j in range(int(table.starts[i]), int(table.starts[i + 1])):
        x, y, bw, bh = table.bbox[j].tolist()
        vals = [(x + bw / 2) / w, (y + bh / 2) / h, bw / w, bh / h]
        parts = ["0"] + [f"{v:.8f}" for v in vals]
        if pose:
            for (px, py), v in zip(table.keypoints[j].tolist(), table.visibility[j].tolist()):
                if v > 0:
                    parts += [f"{px / w:.8f}", f"{py / h:.8f}", str(int(v))]
                else:
                    parts += ["0", "0", "0"]
        lines.append(" ".join(parts))
    return lines


def write_yolo(records, species, out, splits, pose: bool) -> list[Path]:
    """Write every label file and ``data.yaml``.

    ``records``: a list of ImageRecord, or a RecordTable with its ``file_names`` (written
    from the arrays, one image at a time: no object per bird instance).

    Returns
    -------
    list of Path: data.yaml (label files are not listed).
    """
    from .records import RecordTable

    out = Path(out)
    table = records if isinstance(records, RecordTable) else None
    names = table.file_names if table is not None else [rec.file_name for rec in records]
    wanted = {out / label_path(name) for name in names}
    for old in (out / "labels").rglob("*.txt") if (out / "labels").is_dir() else ():
        if old not in wanted:
            old.unlink()                       # labels of an earlier export in this folder
    del wanted
    for i, name in enumerate(names):
        lines = table_lines(table, i, pose) if table is not None else yolo_lines(records[i], pose)
        write_text(out / label_path(name), "\n".join(lines) + "\n")
    names = splits if splits != ["all"] else ["all"]
    # No ``path`` key: Ultralytics then takes the folder of data.yaml as the dataset
    # root, so a moved or copied export still works (a relative ``path`` would be
    # taken relative to Ultralytics' settings ``datasets_dir``, an absolute one breaks
    # when the folder moves).
    data = {"train": f"images/{'train' if 'train' in names else names[0]}",
            "val": f"images/{'val' if 'val' in names else names[0]}",
            "names": {0: species.name}}
    if "test" in names:
        data["test"] = "images/test"
    if pose:
        data["kpt_shape"] = [len(species.keypoint_names), 3]
        data["flip_idx"] = flip_index(species)
        data["kpt_names"] = {0: list(species.keypoint_names)}
    return [write_text(out / "data.yaml", yaml.safe_dump(data, sort_keys=False))]


def read_yolo_labels(path, width: int, height: int, n_keypoints: int = 0):
    """Read one label file back into px.

    Returns
    -------
    boxes : (N, 4) float64, x, y, w, h edge coordinates px.
    keypoints : (N, K, 2) float64 px (NaN where v = 0); visibility (N, K) int.
    """
    rows = [ln.split() for ln in Path(path).read_text().splitlines() if ln.strip()]
    a = np.asarray(rows, dtype=np.float64).reshape(len(rows), -1)
    cx, cy, bw, bh = a[:, 1] * width, a[:, 2] * height, a[:, 3] * width, a[:, 4] * height
    boxes = np.stack([cx - bw / 2, cy - bh / 2, bw, bh], axis=-1)
    k = a[:, 5:5 + 3 * n_keypoints].reshape(len(rows), n_keypoints, 3)
    vis = k[..., 2].astype(int)
    kp = np.where(vis[..., None] > 0, k[..., :2] * [width, height], np.nan)
    return boxes, kp, vis
