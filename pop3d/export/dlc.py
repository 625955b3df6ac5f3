"""DeepLabCut project (labelled data, as DeepLabCut's own labelling tools write it).

Layout::

    config.yaml
    labeled-data/<sequence>-<camera>/img<frame>[_<bird>].png
    labeled-data/<sequence>-<camera>/CollectedData_<scorer>.h5   (key "df_with_missing")
    labeled-data/<sequence>-<camera>/CollectedData_<scorer>.csv
    splits.json                                                   image paths per split

The folder name is the stem of the camera's video (3D-POP: ``<sequence>-CamN.mp4``),
as DeepLabCut expects. Rows are indexed by the MultiIndex ``("labeled-data",
<video>, <image>)``; columns are ``(scorer, bodyparts, coords)`` for a
single-animal project (crops, or one bird everywhere) and ``(scorer,
individuals, bodyparts, coords)`` for a multi-animal one. Coordinates are px
with OpenCV pixel centres; keypoints that are not labelled are NaN (DeepLabCut
has no visibility flag, so occluded points are present unless the export
drops them). ``pd.read_hdf(path)`` and ``pd.read_csv(path, header=[0, 1, 2(, 3)],
index_col=[0, 1, 2])`` read the files back as DeepLabCut does; pop3d reads them
back with :func:`pop3d.qa.predictions.read_prediction_file` (h5py, no pandas).

:func:`~pop3d.io.dlc_tables.dlc_table` and :func:`~pop3d.io.dlc_tables.write_dlc_tables`
(in :mod:`pop3d.io.dlc_tables`) are the one DeepLabCut writer of pop3d: the labelled data
here and the simulated detector's predictions (``write_dlc_predictions``, DeepLabCut's
``analyze_videos`` layout: an integer frame index and ``x, y, likelihood`` per body part).

Multi-animal ``individuals``: the bird IDs when every sequence has the same
birds; otherwise slots ``bird1..birdN`` filled in ``Subjects`` order (and
``identity: false``), with the slot -> bird mapping of every sequence with exported
images in ``splits.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from ..atomic import write_text
from ..io.dlc_tables import dlc_table, write_dlc_predictions, write_dlc_tables

__all__ = ["dlc_image_name", "write_dlc", "read_dlc_labels", "dlc_table", "write_dlc_tables",
           "write_dlc_predictions", "dlc_individuals", "dlc_config", "dlc_splits_text"]


def dlc_image_name(rec, ext: str = "png") -> str:
    """Relative image path of a record inside the DeepLabCut project."""
    bird = f"_{rec.instances[0].bird}" if rec.window is not None and rec.instances else ""
    return f"labeled-data/{rec.sequence}-{rec.camera}/img{rec.frame:06d}{bird}.{ext}"


def dlc_individuals(bird_lists: dict) -> tuple[list[str], bool, dict]:
    """Individual names, whether they are identities, and the slot map of each sequence.

    Parameters
    ----------
    bird_lists : dict, ``{sequence: [bird ID, ...]}`` of the sequences with exported images.

    Returns
    -------
    (individuals, identity, ``{sequence: {bird: individual}}``): the bird IDs when every
    sequence has the same birds, else slots ``bird1..birdN`` in ``Subjects`` order.
    """
    sets = {tuple(b) for b in bird_lists.values()}
    if len(sets) == 1:
        birds = list(next(iter(sets)))
        return birds, True, {s: {b: b for b in birds} for s in bird_lists}
    slots = [f"bird{i + 1}" for i in range(max(len(b) for b in sets))]
    return slots, False, {s: {b: slots[i] for i, b in enumerate(birds)} for s, birds in bird_lists.items()}


def _individuals(records, sources) -> tuple[list[str], bool, dict]:
    used = sorted({r.source for r in records})
    return dlc_individuals({sources[i].name: list(sources[i].birds) for i in used})


def write_dlc(records, sources, species, out, splits, scorer: str = "pop3d") -> list[Path]:
    """Write the labelled data, ``config.yaml`` and ``splits.json``.

    Returns
    -------
    list of Path written (config, h5 and csv files).
    """
    out = Path(out)
    crops = any(r.window is not None for r in records)
    multi = not crops and any(len(s.birds) > 1 for s in {r.source: sources[r.source]
                                                          for r in records}.values())
    parts = list(species.keypoint_names)
    individuals, identity, slot = _individuals(records, sources) if multi else ([], False, {})
    written = []
    by_video: dict[str, list] = {}
    for r in records:
        by_video.setdefault(f"{r.sequence}-{r.camera}", []).append(r)
    for video, recs in sorted(by_video.items()):
        df = _frame(recs, sources, parts, scorer, individuals, slot, multi)
        folder = out / "labeled-data" / video
        written += _write_df(df, folder / f"CollectedData_{scorer}")
    cfg = _config(out, records, sources, species, scorer, multi, individuals, identity)
    written.append(write_text(out / "config.yaml", yaml.safe_dump(cfg, sort_keys=False)))
    split_map = {s: [r.file_name for r in records if r.split == s] for s in splits}
    written.append(write_text(out / "splits.json", dlc_splits_text(split_map, slot)))
    return written


def dlc_splits_text(split_map: dict, slots: dict) -> str:
    """``splits.json``: image paths per split and the individual slot of each sequence's birds."""
    return json.dumps({"splits": split_map, "individual_slots": slots}, indent=1)


def _frame(recs, sources, parts, scorer, individuals, slot, multi) -> pd.DataFrame:
    """One video's labels as DeepLabCut's DataFrame (row index labeled-data, video, image)."""
    K = len(parts)
    index = [tuple(r.file_name.split("/")) for r in recs]
    if not multi:
        data = np.full((len(recs), K, 2), np.nan)
        for i, r in enumerate(recs):
            if r.instances:
                data[i] = r.instances[0].keypoints
        return dlc_table(data, index, scorer, parts)
    data = np.full((len(recs), len(individuals), K, 2), np.nan)
    pos = {n: i for i, n in enumerate(individuals)}
    for i, r in enumerate(recs):
        m = slot[r.sequence]
        for inst in r.instances:
            data[i, pos[m[inst.bird]]] = inst.keypoints
    return dlc_table(data, index, scorer, parts, individuals=individuals)


def _write_df(df: pd.DataFrame, stem: Path) -> list[Path]:
    """Write ``stem.h5`` and ``stem.csv`` atomically."""
    return write_dlc_tables(df, stem)


def _config(out, records, sources, species, scorer, multi, individuals, identity) -> dict:
    """DeepLabCut ``config.yaml`` content."""
    parts = list(species.keypoint_names)
    videos = {}
    for r in records:
        src = sources[r.source]
        path = (src.video_paths or [None] * len(src.camera_names))[r.camera_index]
        key = str(path) if path else f"videos/{r.sequence}-{r.camera}.mp4"
        w, h = (int(v) for v in src.image_sizes[r.camera_index])
        videos[key] = {"crop": f"0, {w}, 0, {h}"}
    skeleton = [[a, b] for a, b in species.skeleton if a in parts and b in parts]
    return dlc_config(out, videos, parts, skeleton, scorer, multi, individuals, identity)


def dlc_config(out, video_sets: dict, parts, skeleton, scorer, multi, individuals, identity) -> dict:
    """DeepLabCut ``config.yaml`` content from its parts (also used by the batch merge)."""
    cfg = {"Task": "pop3d", "scorer": scorer, "date": "export", "multianimalproject": multi,
           "identity": identity if multi else None, "project_path": str(Path(out).resolve()),
           "video_sets": video_sets}
    if multi:
        cfg.update({"individuals": list(individuals), "uniquebodyparts": [],
                    "multianimalbodyparts": list(parts), "bodyparts": "MULTI!"})
    else:
        cfg["bodyparts"] = list(parts)
    cfg.update({"start": 0, "stop": 1, "numframes2pick": 20, "skeleton": skeleton,
                "skeleton_color": "black", "pcutoff": 0.6, "dotsize": 12, "alphavalue": 0.7,
                "colormap": "rainbow", "TrainingFraction": [0.95], "iteration": 0,
                "default_net_type": "resnet_50", "default_augmenter": "default",
                "snapshotindex": -1, "batch_size": 8, "cropping": False,
                "x1": 0, "x2": 640, "y1": 277, "y2": 624, "corner2move2": [50, 50],
                "move2corner": True})
    return cfg


def read_dlc_labels(h5_path) -> pd.DataFrame:
    """Read a ``CollectedData_<scorer>.h5`` as DeepLabCut's DataFrame, with h5py only.

    Never ``pd.read_hdf`` (PyTables unpickles data from the file); parsed in a
    child process (:func:`pop3d.guard.guarded`).
    """
    from ..guard import guarded
    from ..io.h5tables import read_pandas_table

    t = guarded(read_pandas_table, Path(h5_path), what="HDF5 file")
    names = t["level_names"] if any(t["level_names"]) else None
    cols = pd.MultiIndex.from_tuples(t["columns"], names=names)
    rows = t["index"]
    if isinstance(rows, np.ndarray):
        index = pd.Index(rows)
    else:
        index = pd.MultiIndex.from_tuples(rows) if rows and len(rows[0]) > 1 else \
            pd.Index([r[0] for r in rows])
    return pd.DataFrame(t["values"], index=index, columns=cols)
