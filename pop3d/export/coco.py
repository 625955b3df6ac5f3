"""COCO keypoints JSON.

Layout written below the export folder::

    annotations.json              every image
    annotations_<split>.json      one per split (when splitting)
    images/<split>/<sequence>/<camera>/F<frame>[_<bird>].<ext>

Keypoints are ``[x, y, v]`` triplets in px with OpenCV pixel centres (COCO
keypoints are pixel indices too), ``v`` 0 = not labelled (written as 0, 0, 0),
1 = labelled but occluded, 2 = visible. ``bbox`` is x, y, w, h in edge
coordinates ([0, W] x [0, H]), clamped. The category's ``skeleton`` is 1-based,
as COCO's. Extra fields (ignored by pycocotools) make every image traceable:
``sequence``, ``camera``, ``frame``, ``split`` and ``crop`` = [x0, y0, side, out]
(source px offset and side of the crop, and its output side; null for full frames).

:func:`coco_dict` is the dictionary of some image records (the definition of the
content); :func:`write_coco` writes exactly its ``json.dumps`` text, streamed from a
:class:`~pop3d.export.records.RecordTable` by :mod:`pop3d.export.coco_stream`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .boxes import CropWindow, from_crop

__all__ = ["coco_dict", "coco_image_name", "coco_names", "read_coco_keypoints", "write_coco"]


def coco_image_name(rec, ext: str = "jpg") -> str:
    """Relative image path of a record."""
    bird = f"_{rec.instances[0].bird}" if rec.window is not None and rec.instances else ""
    return f"images/{rec.split}/{rec.sequence}/{rec.camera}/F{rec.frame:06d}{bird}.{ext}"


def coco_names(table, ext: str = "jpg") -> list[str]:
    """:func:`coco_image_name` of every image of a RecordTable, (N,) str."""
    seqs, cams = table.names("sequence"), table.names("camera")
    birds = table.names("bird")
    first = table.starts[:-1]
    own = (table.window[:, 2] > 0) & (table.starts[1:] > first)
    tags = [f"_{birds[j]}" if o else "" for j, o in zip(first.tolist(), own.tolist())]
    return [f"images/{sp}/{sq}/{cm}/F{fr:06d}{tag}.{ext}" for sp, sq, cm, fr, tag in
            zip(table.split.tolist(), seqs, cams, table.frame.tolist(), tags)]


def _category(species) -> dict:
    names = list(species.keypoint_names)
    pos = {n: i + 1 for i, n in enumerate(names)}
    skel = [[pos[a], pos[b]] for a, b in species.skeleton if a in pos and b in pos]
    flips = [[pos[a], pos[b]] for a, b in species.flip_pairs if a in pos and b in pos]
    return {"id": 1, "name": species.name, "supercategory": "animal", "keypoints": names,
            "skeleton": skel, "flip_pairs": flips}


def _keypoint_lists(instances) -> tuple[list, list]:
    """COCO ``keypoints`` lists (x, y rounded to 4 decimals, 0, 0 where v = 0, then int v)
    and ``num_keypoints`` of every instance, computed for all instances at once."""
    if not instances:
        return [], []
    if len({np.shape(inst.keypoints) for inst in instances}) > 1:   # mixed body plans: one by one
        pairs = [_keypoint_lists([inst]) for inst in instances]
        return [p[0][0] for p in pairs], [p[1][0] for p in pairs]
    vis = np.stack([np.asarray(inst.visibility) for inst in instances])          # (N, K)
    kp = np.stack([np.asarray(inst.keypoints, dtype=np.float64) for inst in instances])  # (N, K, 2)
    kp = np.round(np.where(vis[..., None] > 0, kp, 0.0), 4)
    trips = np.concatenate([kp, vis[..., None].astype(np.float64)], axis=2).reshape(len(instances), -1)
    ints = vis.astype(np.float64).astype(np.int64).tolist()
    lists = []
    for row, v in zip(trips.tolist(), ints):
        row[2::3] = v
        lists.append(row)
    return lists, (vis > 0).sum(axis=1).tolist()


def _image_entry(rec) -> dict:
    return {"id": rec.index + 1, "file_name": rec.file_name, "width": rec.width,
            "height": rec.height, "sequence": rec.sequence, "camera": rec.camera,
            "frame": rec.frame, "split": rec.split,
            "crop": rec.window.as_list() if rec.window else None,
            "bird": rec.instances[0].bird if rec.window and rec.instances else None}


def _annotation_entry(rec, inst, ann_id: int, keypoints: list, count: int) -> dict:
    x, y, w, h = (round(float(v), 4) for v in inst.bbox)
    return {"id": ann_id, "image_id": rec.index + 1, "category_id": 1,
            "keypoints": keypoints, "num_keypoints": count,
            "bbox": [x, y, w, h], "area": round(w * h, 4), "iscrowd": 0, "bird": inst.bird}


def _header(description: str) -> dict:
    return {"info": {"description": description, "version": "1.0"}, "licenses": []}


def coco_dict(records, species, description: str = "pop3d export") -> dict:
    """The COCO dictionary of some image records (:func:`write_coco` writes its JSON text)."""
    images, anns = [], []
    kps, counts = _keypoint_lists([inst for rec in records for inst in rec.instances])
    n = 0
    for rec in records:
        images.append(_image_entry(rec))
        for inst in rec.instances:
            anns.append(_annotation_entry(rec, inst, len(anns) + 1, kps[n], counts[n]))
            n += 1
    return {**_header(description), "images": images, "annotations": anns,
            "categories": [_category(species)]}


def write_coco(table, species, out, splits, description: str = "pop3d export") -> list[Path]:
    """Write ``annotations.json`` and one ``annotations_<split>.json`` per split.

    The JSON is streamed into the atomic temporary file (:mod:`pop3d.export.coco_stream`):
    the same text as ``json.dumps(coco_dict(records, species))`` without a dictionary
    per instance.

    Parameters
    ----------
    table : RecordTable (file names set).
    species : Species
    out : Path
    splits : list of str, split names ("all" alone = no split files).

    Returns
    -------
    list of Path written.
    """
    from .coco_stream import write_coco_json

    out = Path(out)
    head, cat = _header(description), _category(species)
    written = [write_coco_json(out / "annotations.json", table, None, head, cat)]
    if splits != ["all"]:
        for s in splits:
            written.append(write_coco_json(out / f"annotations_{s}.json", table, s, head, cat))
    return written


def read_coco_keypoints(path) -> list[dict]:
    """Read back a pop3d COCO file with keypoints in source-frame px.

    Returns
    -------
    list of dict per annotation: ``sequence``, ``camera``, ``frame``, ``bird``,
    ``keypoints`` (K, 2) float64 source px (crop and scale undone; NaN where v = 0),
    ``visibility`` (K,) int.
    """
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    images = {im["id"]: im for im in data["images"]}
    out = []
    for a in data["annotations"]:
        im = images[a["image_id"]]
        trip = np.asarray(a["keypoints"], dtype=np.float64).reshape(-1, 3)
        kp = np.where(trip[:, 2:3] > 0, trip[:, :2], np.nan)
        if im.get("crop"):
            kp = from_crop(kp, CropWindow(*im["crop"]))
        out.append({"sequence": im["sequence"], "camera": im["camera"], "frame": im["frame"],
                    "bird": a["bird"], "keypoints": kp, "visibility": trip[:, 2].astype(int)})
    return out
