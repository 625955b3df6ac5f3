"""Stream a COCO keypoints file from a :class:`~pop3d.export.records.RecordTable`.

The text is exactly ``json.dumps(coco_dict(records, species))`` (default separators,
ASCII escapes), written piece by piece into the atomic temporary file: the image
entries with one f-string each, the annotations in chunks of rows built as character
matrices (:mod:`pop3d.export.json_numbers`), so no dictionary per instance and no
whole-file string is ever held. A chunk with a value ``json_numbers`` cannot write
exactly (NaN, infinity, ``|v| >= 1e9``) is written with ``json.dumps`` instead.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from .coco import _annotation_entry, _keypoint_lists
from .json_numbers import (
    int_chars,
    literal,
    representable,
    round4_chars,
    rounded4,
    rows_to_bytes,
    strings_chars,
)

__all__ = ["CHUNK", "write_coco_json"]

CHUNK = 20_000  #: annotations per character matrix (about 10 MB each)


def write_coco_json(path, table, split, header: dict, category: dict) -> Path:
    """Write the COCO file of the images of ``split`` (None: every image).

    Parameters
    ----------
    path : Path, destination (written atomically)
    table : RecordTable, file names set
    split : str or None
    header : dict, ``info`` and ``licenses``
    category : dict, the one category

    Returns
    -------
    Path
    """
    path = Path(path)
    n = len(table)
    images = np.arange(n) if split is None else np.flatnonzero(table.split == split)
    keep = np.ones(n, dtype=bool) if split is None else table.split == split
    inst = np.flatnonzero(keep[table.inst_image])
    with atomic_write(path, "wb") as fh:
        fh.write(json.dumps(header)[:-1].encode("ascii") + b', "images": [')
        for lo in range(0, images.size, CHUNK):
            fh.write((", " if lo else "").encode() + _image_text(table, images[lo:lo + CHUNK]))
        fh.write(b'], "annotations": [')
        birds, codes = _bird_codes(table)
        for lo in range(0, inst.size, CHUNK):
            j = inst[lo:lo + CHUNK]
            text = _annotation_rows(table, j, lo + 1, birds, codes[j])
            if text is None:
                text = _annotation_dumps(table, j, lo + 1)
            fh.write((b", " if lo else b"") + text)
        fh.write(b'], "categories": [' + json.dumps(category).encode("ascii") + b"]}")
    return path


def _image_text(table, idx) -> bytes:
    """``json.dumps`` of the image entries ``idx``, joined by ``", "``."""
    d = json.dumps
    seqs = [d(s.name) for s in table.sources]
    cams = [[d(c) for c in s.camera_names] for s in table.sources]
    bird_names = [[d(b) for b in s.birds] for s in table.sources]
    first = table.starts[idx]
    has_inst = table.starts[idx + 1] > first
    parts = []
    for i, si, ci, w, h, fr, sp, win, fi, has in zip(
            idx.tolist(), table.source[idx].tolist(), table.camera[idx].tolist(),
            table.width[idx].tolist(), table.height[idx].tolist(), table.frame[idx].tolist(),
            table.split[idx].tolist(), table.window[idx].tolist(), first.tolist(),
            has_inst.tolist()):
        crop = f"[{win[0]}, {win[1]}, {win[2]}, {win[3]}]" if win[2] > 0 else "null"
        bird = bird_names[si][int(table.inst_bird[fi])] if win[2] > 0 and has else "null"
        parts.append(f'{{"id": {i + 1}, "file_name": {d(table.file_names[i])}, "width": {w}, '
                     f'"height": {h}, "sequence": {seqs[si]}, "camera": {cams[si][ci]}, '
                     f'"frame": {fr}, "split": {d(sp)}, "crop": {crop}, "bird": {bird}}}')
    return ", ".join(parts).encode("ascii")


def _bird_codes(table):
    """JSON-encoded bird names and (M,) the code of every instance's bird."""
    names, offsets = [], []
    for src in table.sources:
        offsets.append(len(names))
        names += [json.dumps(b).encode("ascii") for b in src.birds]
    src_of = table.source[table.inst_image]
    return names, np.asarray(offsets, dtype=np.int64)[src_of] + table.inst_bird


def _annotation_rows(table, j, first_id: int, birds, codes) -> bytes | None:
    """Annotations ``j`` (ids from ``first_id``) as JSON text; None if not exactly writable."""
    vis = table.visibility[j]
    kp = np.where(vis[..., None] > 0, table.keypoints[j], 0.0)
    box = table.bbox[j]
    if not (representable(kp) and representable(box)) or vis.min(initial=0) < 0 \
            or vis.max(initial=0) > 9 or vis.shape[1] == 0:
        return None
    area = rounded4(box[:, 2]) * rounded4(box[:, 3])
    if not representable(area):
        return None
    m, K = vis.shape
    sep = literal(", ", (m, K))
    kpb = np.concatenate([round4_chars(kp[..., 0], python=False), sep,
                          round4_chars(kp[..., 1], python=False), sep, int_chars(vis)[..., -1:],
                          sep], axis=-1).reshape(m, -1)[:, :-2]
    boxb = np.concatenate([round4_chars(box), literal(", ", (m, 4))], axis=-1).reshape(m, -1)[:, :-2]
    ids = np.arange(first_id, first_id + m)
    rows = rows_to_bytes([
        literal('{"id": ', (m,)), int_chars(ids), literal(', "image_id": ', (m,)),
        int_chars(table.inst_image[j] + 1),
        literal(', "category_id": 1, "keypoints": [', (m,)), kpb,
        literal('], "num_keypoints": ', (m,)), int_chars((vis > 0).sum(axis=1)),
        literal(', "bbox": [', (m,)), boxb, literal('], "area": ', (m,)), round4_chars(area),
        literal(', "iscrowd": 0, "bird": ', (m,)), strings_chars(birds, codes),
        literal("}, ", (m,))])
    return rows[:-2]


def _annotation_dumps(table, j, first_id: int) -> bytes:
    """The slow exact path: ``json.dumps`` of each annotation's dictionary."""
    out, recs = [], {}
    for k, jj in enumerate(j.tolist()):
        i = int(table.inst_image[jj])
        rec = recs.get(i) or recs.setdefault(i, table.records(i, i + 1)[0])
        inst = rec.instances[jj - int(table.starts[i])]
        kps, counts = _keypoint_lists([inst])
        out.append(json.dumps(_annotation_entry(rec, inst, first_id + k, kps[0], counts[0])))
    return ", ".join(out).encode("ascii")
