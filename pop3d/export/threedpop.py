"""3D-POP layout subsets and the N6000-style image JSON.

``3dpop``: a dataset root (``Pop3DMetadata.csv``, ``PigeonNN/<trial>/``) written
by the reader's own writer (:func:`pop3d.write_sequence`), with the body plan in
``POP3DAP_Data/species.toml``, so ``pop3d.read_sequence`` reads it back. It holds
the points the export uses (the workspace's propagation and fixes when present,
boxes by the published rule from them; uncertain keypoints blanked with
``--exclude-uncertain``). Rows keep their video frame numbers (they index the original
videos, linked under ``Videos/``); frames that are not selected (in any camera)
are empty; a sequence with no selected frame is left out. With splits, ``TrainingSplit/<Train|Val|Test>/<T>-CamN-*.csv`` hold
each split's rows. Unlike the published TrainingSplit, no cut videos are made and
``frame`` is not renumbered.

``n6000``: the image benchmark format of 3D-POP (not COCO): per split
``Annotation/<Split>-3D.json`` (one entry per frame, ``CameraData`` per camera with
``Path``, ``BBox`` corners ``[x1, y1, x2, y2]`` and ``Keypoint2D``) and
``<Split>-2D.json`` (one seeded-random view per frame, its image copied to
``<Split>/MixedViews/Cam<k>-<T>-F<frame>.jpg``); images ``<Split>/CamN/<T>-F<frame>.jpg``;
calibration pickles under ``Calibration/``. Keypoints only (no markers), names
without the bird ID. Every frame lists all selected cameras in ``CameraData``
(in camera order, as the official ``ImageReader`` expects), each with its image;
a bird appears in a camera's ``BBox``/``Keypoint2D`` where it is labelled there.
Missing keypoints are left out of their bird's dict (the published JSON has
none, because it sampled complete frames only, and ``ImageReader`` cannot draw
a ``null``); ``nulls=True`` writes them as ``null`` instead.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from ..errors import Pop3dError
from .sampling import sequence_rng

__all__ = ["write_3dpop", "n6000_image_name", "n6000_mixed_records", "write_n6000"]


def _split_dir(split: str) -> str:
    return split.capitalize()


def write_3dpop(selection, out) -> list[Path]:
    """Write the selected frames of every source in the 3D-POP layout below ``out``."""
    from ..io.dataset import write_sequence

    out = Path(out)
    im = selection.images
    written = []
    for si, src in enumerate(selection.sources):
        seq = src.sequence
        if seq is None:
            raise Pop3dError(f"{src.name}: the 3dpop format needs a sequence read from disk")
        sel = im["source"] == si
        rows = np.unique(im["row"][sel])
        if rows.size == 0:                # nothing selected: no empty sequence in the subset
            continue
        keep = np.zeros(seq.n_frames, dtype=bool)
        keep[rows] = True
        blank = src.uncertain if selection.options.exclude_uncertain else None
        arrays = _LayoutArrays(seq, keep, blank, src.layout_on_disk)
        with arrays.points3d() as p3:
            seq_dir = write_sequence(seq, out, float_format="%.6f", points3d=p3, camera_arrays=arrays.camera)
            written.append(_write_species(seq, seq_dir))
            _link_videos(seq, seq_dir)
            if selection.splits != ["all"]:
                _write_training_splits(seq, arrays, p3, seq_dir, selection, sel)
    return written


class _LayoutArrays:
    """What the 3D-POP layout holds of one sequence: copies, one camera's at a time.

    The rows not in ``keep`` (F,) are empty (NaN), and so are the keypoints ``blank``
    (B, K) bool of every frame (``--exclude-uncertain``; boxes are kept); the sequence
    is left as it was. With ``on_disk`` the sequence was read without its filtered
    2D and boxes (``read_sequence(tables="points")``): they are read from its published
    files one camera at a time, as ``tables="all"`` would have laid them (at 36,000 frames
    x 10 birds the four cameras' are ~0.4 GB, never held at once).
    """

    def __init__(self, seq, keep, blank, on_disk: bool):
        self.seq, self.keep, self.on_disk = seq, keep, on_disk
        self.blank = None
        if blank is not None:
            b, k = np.nonzero(blank)
            self.blank = (b, np.asarray(seq.species.keypoint_point_index)[k])
        self.any_filtered = on_disk and any(self._files(ci)["keypoint2d_filtered"].exists()
                                            for ci in range(len(seq.cameras)))

    @contextlib.contextmanager
    def points3d(self):
        """(F, B, P, 3) world mm, while the block runs: the sequence's own array with the rows
        not kept emptied, put back afterwards (a copy of those rows only); a copy when keypoints
        are blanked or the array is read-only."""
        p3 = self.seq.points3d
        if self.blank is not None or not p3.flags.writeable:
            yield self._rows(p3, points=True)
            return
        drop = np.flatnonzero(~self.keep)
        saved = p3[drop]
        p3[drop] = np.nan
        try:
            yield p3
        finally:
            p3[drop] = saved

    def _files(self, ci: int) -> dict:
        from ..io.layout import sequence_files

        return sequence_files(self.seq.path, self.seq.name, self.seq.camera_names[ci])

    def _rows(self, a, points: bool, copy: bool = True):
        """``a`` (F, ...) with the rows not kept (and, for points, the blanked keypoints) NaN
        (``copy=False``: ``a`` itself, a float64 array of this writer's, is emptied)."""
        out = np.array(a, dtype=np.float64) if copy else a
        out[~self.keep] = np.nan
        if points and self.blank is not None:
            out[:, self.blank[0], self.blank[1]] = np.nan
        return out

    def camera(self, ci: int, filtered: bool = True) -> tuple:
        """(points2d (F, B, P, 2), filtered (F, B, P, 2) or None = points2d, bbox (F, B, 4)) of camera ``ci``.

        ``filtered=False``: None for the filtered 2D (not read).
        """
        seq = self.seq
        p2 = self._rows(seq.points2d[ci], points=True)
        if not self.on_disk:
            filt = seq.points2d_filtered
            filt = None if filt is None or not filtered else self._rows(filt[ci], points=True)
            return p2, filt, self._rows(seq.bbox[ci], points=False)
        from ..io.dataset import read_camera_table

        box = read_camera_table(seq, "bbox", ci)
        box = np.full((seq.n_frames, len(seq.birds), 4), np.nan) if box is None else \
            self._rows(box, points=False, copy=False)
        return p2, self._filtered(ci, p2) if filtered and self.any_filtered else None, box

    def _filtered(self, ci: int, p2):
        """Camera ``ci``'s Keypoint2DFiltered (NaN without the file; ``p2`` when its bytes are the Keypoint2D's)."""
        from ..io.dataset import read_camera_table
        from ..io.seqtables import same_bytes

        f = self._files(ci)
        if not f["keypoint2d_filtered"].exists():
            return np.full(p2.shape, np.nan)
        if f["keypoint2d"].exists() and same_bytes(f["keypoint2d"], f["keypoint2d_filtered"]):
            return p2
        return self._rows(read_camera_table(self.seq, "keypoint2d_filtered", ci), points=True, copy=False)


def _write_training_splits(seq, arrays: _LayoutArrays, p3, seq_dir: Path, selection, sel) -> None:
    """``TrainingSplit/<Split>/<T>-CamN-*.csv``: the rows of each split (``arrays``, ``p3``: the layout's)."""
    from ..io.csvtable import write_table
    from ..io.layout import columns_2d, columns_3d, columns_bbox

    im = selection.images
    birds, pts = seq.birds, seq.point_names
    c2, c3, cb = columns_2d(birds, pts), columns_3d(birds, pts), columns_bbox(birds)
    split_rows = {s: np.unique(im["row"][sel & (im["split"] == s)]) for s in selection.splits}
    split_rows = {s: r for s, r in split_rows.items() if r.size}
    for ci, cam in enumerate(seq.cameras):
        p2_all, _, box = arrays.camera(ci, filtered=False)
        for s, r in split_rows.items():
            stem = seq_dir / "TrainingSplit" / _split_dir(s) / f"{seq.name}-{cam.name}"
            p2 = p2_all[r].reshape(r.size, -1)
            write_table(f"{stem}-Keypoint2D.csv", r, c2, p2)
            write_table(f"{stem}-Keypoint2DFiltered.csv", r, c2, p2)
            write_table(f"{stem}-Keypoint3D.csv", r, c3, p3[r].reshape(r.size, -1))
            write_table(f"{stem}-BBox.csv", r, cb, box[r].reshape(r.size, -1))


def _write_species(seq, seq_dir: Path) -> Path:
    """Write the body plan beside the sequence, so ``read_sequence`` reads it back."""
    from ..io.calibration import write_sidecar
    from ..io.layout import workspace_dir
    from ..species import write_species

    p = write_species(seq.species, workspace_dir(seq_dir) / "species.toml")
    write_sidecar(seq_dir, {"species_file": "species.toml"})
    return Path(p) if p else workspace_dir(seq_dir) / "species.toml"


def _link_videos(seq, seq_dir: Path) -> None:
    """Symlink the original videos into ``Videos/`` (frame numbers refer to them)."""
    for p in seq.video_paths:
        if p and Path(p).exists():
            dst = seq_dir / "Videos" / Path(p).name
            dst.parent.mkdir(parents=True, exist_ok=True)
            if not dst.exists() and Path(p).resolve() != dst.resolve():
                os.symlink(Path(p).resolve(), dst)


def n6000_image_name(rec, ext: str = "jpg") -> str:
    """``<Split>/<CamN>/<T>-F<frame>.jpg``."""
    return f"{_split_dir(rec.split)}/{rec.camera}/{rec.sequence}-F{rec.frame}.{ext}"


def n6000_mixed_records(records, seed: int, ext: str = "jpg") -> dict:
    """One seeded-random view per (source, frame): ``{(source, row): record copy}``.

    The copies carry the MixedViews file name ``<Split>/MixedViews/Cam<k>-<T>-F<frame>.jpg``.
    """
    groups: dict[tuple[int, int], list] = {}
    for r in records:
        groups.setdefault((r.source, r.row), []).append(r)
    out = {}
    for key, recs in sorted(groups.items()):
        rng = sequence_rng(seed, f"mixed:{recs[0].sequence}:{recs[0].frame}")
        views = [r for r in recs if r.instances] or recs
        pick = views[int(rng.integers(len(views)))]
        mixed = dataclasses.replace(pick, file_name=f"{_split_dir(pick.split)}/MixedViews/"
                                    f"{pick.camera}-{pick.sequence}-F{pick.frame}.{ext}")
        out[key] = mixed
    return out


def _kp_dict(names, arr, nulls: bool = False) -> dict:
    """{name: [x, y(, z)]}; missing keypoints are left out (``null`` with ``nulls``)."""
    miss = np.isnan(arr).any(axis=-1)
    return {n: (None if m else [float(round(x, 6)) for x in v])
            for n, v, m in zip(names, arr, miss) if nulls or not m}


def _cam_entry(rec, names, nulls: bool = False) -> dict:
    box = {i.bird: [round(float(i.bbox[0]), 4), round(float(i.bbox[1]), 4),
                    round(float(i.bbox[0] + i.bbox[2]), 4), round(float(i.bbox[1] + i.bbox[3]), 4)]
           for i in rec.instances}
    kp = {i.bird: _kp_dict(names, i.keypoints, nulls) for i in rec.instances}
    return {"CamName": rec.camera, "Path": rec.file_name, "BBox": box, "Keypoint2D": kp}


def write_n6000(records, mixed, sources, species, out, splits, nulls: bool = False) -> list[Path]:
    """Write ``Annotation/<Split>-3D.json`` / ``-2D.json`` and copy calibration pickles.

    ``nulls``: write missing keypoints as ``null`` instead of leaving them out. Streamed: each
    frame's entries are made and written in turn (the bytes of one ``json.dumps`` of the
    document, without the document in memory).
    """
    out = Path(out)
    names = list(species.keypoint_names)
    import datetime as _dt

    info = {"Description": "Sampled 3D ground truth Data from 3D-POP dataset (pop3d export)",
            "Collated by": "pop3d", "Date": _dt.date.today().strftime("%d/%m/%Y"),
            "Keypoints": names}
    groups: dict[tuple[int, int], list] = {}
    for r in records:
        groups.setdefault((r.source, r.row), []).append(r)
    written = []
    for s in splits:
        keys = [key for key, recs in sorted(groups.items()) if recs[0].split == s]
        paths = [out / "Annotation" / f"{_split_dir(s)}-{kind}.json" for kind in ("3D", "2D")]
        with atomic_write(paths[0], "w") as f3, atomic_write(paths[1], "w") as f2:
            for fh in (f3, f2):
                fh.write('{"info": ' + json.dumps({**info, "TotalImages": len(keys)}) + ', "Annotations": [')
            for n, key in enumerate(keys):
                a3, a2 = _n6000_entries(n, groups[key], mixed[key], sources[key[0]], key[1], names, nulls)
                f3.write((", " if n else "") + json.dumps(a3))
                f2.write((", " if n else "") + json.dumps(a2))
            for fh in (f3, f2):
                fh.write("]}")
        written += paths
    _copy_calibration(sources, out)
    return written


def _n6000_entries(n: int, recs, mixed_rec, src, row: int, names, nulls: bool) -> tuple[dict, dict]:
    """The ``-3D.json`` and ``-2D.json`` entries of one frame (image id ``n``, its views ``recs``)."""
    birds = sorted({i.bird for r in recs for i in r.instances}, key=src.birds.index)
    k3 = {b: _kp_dict(names, src.points3d[row, src.birds.index(b)], nulls)
          for b in birds} if src.points3d is not None else {}
    entry = {"Image-ID": n, "BirdID": birds, "Keypoint3D": k3}
    m = _cam_entry(mixed_rec, names, nulls)
    return ({**entry, "CameraData": [_cam_entry(r, names, nulls) for r in recs]},
            {**entry, "Path": m["Path"], "Keypoint2D": m["Keypoint2D"], "BBox": m["BBox"]})


def _copy_calibration(sources, out: Path) -> None:
    """Copy each sequence's Intrinsics/Extrinsics pickles to ``Calibration/``."""
    for src in sources:
        if src.path is None:
            continue
        for p in sorted((Path(src.path) / "CalibrationInfo").glob("*-Cam*-*trinsics.p")):
            dst = out / "Calibration" / p.name
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, dst)
