"""Writing propagation results: the published ``Annotation/`` layout and a native npz.

Published layout (as in the 3D-POP dataset, docs/dataset.md), one set per camera ``CamN`` in the
workspace's ``Annotation/`` folder (never the sequence's own ``Annotation/``):

* ``T-CamN-Keypoint2D.csv``: ``,frame,<bird>_<point>_x,<bird>_<point>_y,...`` px,
  empty field where the point is not visible;
* ``T-CamN-Keypoint3D.csv``: ``,frame,<bird>_<point>_x,_y,_z`` world mm;
* ``T-CamN-BBox.csv``: ``,frame,<bird>_BBox_x,_y,_w,_h`` px.

Numbers are written with 6 decimals. When two cameras have identical 3D rows (the
same sync), the 3D text is encoded once and reused. Two cameras are written at a
time (threads: the encoder and the disk writes release the GIL), the bytes those of
one camera after the other.

The native ``T.propagation.npz`` holds the arrays themselves (3D stored once,
at Cam1's sync; the per-camera 3D CSVs differ only if the cameras' syncs do) for the app: ``points3d`` (F, B, P, 3), ``points2d``
(C, F, B, P, 2), ``visible`` (C, F, B, P), ``bbox`` (C, F, B, 4), ``frames``,
``birds``, ``point_names``, ``cameras``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from ..errors import FormatError
from ..io.csvtable import encode_blocks, write_table
from ..io.layout import columns_2d, columns_3d, columns_bbox
from ..io.npz import load_npz, map_npz
from .propagate import Propagation

__all__ = ["annotation_paths", "write_annotation", "write_propagation_npz", "read_propagation_npz"]


def annotation_paths(folder: str | Path, trial: str, cam: str) -> dict[str, Path]:
    """The three published-layout files of one camera in ``folder``."""
    folder = Path(folder)
    return {kind: folder / f"{trial}-{cam}-{kind}.csv" for kind in ("Keypoint2D", "Keypoint3D", "BBox")}


def write_annotation(folder: str | Path, trial: str, cam_names, prop: Propagation, points3d_per_cam=None,
                     progress=None, files=None) -> list[Path]:
    """Write the published-layout CSVs of every camera.

    Parameters
    ----------
    folder : Path, the workspace ``Annotation/`` folder
    trial : str, sequence name used in file names
    cam_names : list of C str (``Cam1`` ...)
    prop : Propagation
    points3d_per_cam : list of C (F, B, P, 3) arrays, optional
        3D per camera when cameras have different syncs (default: ``prop.points3d`` for all).
    progress : callable, optional, called with a short label after each file
    files : pop3d.atomic.FileSet, optional
        Stage the files in this set (committed together with the rest of the step's outputs).

    Returns
    -------
    list of written paths
    """
    from concurrent.futures import ThreadPoolExecutor

    F, B, P = prop.points3d.shape[:3]
    h2, h3, hb = (columns_2d(prop.birds, prop.point_names), columns_3d(prop.birds, prop.point_names),
                  columns_bbox(prop.birds))
    per_cam = [prop.points3d if points3d_per_cam is None else points3d_per_cam[ci] for ci in range(len(cam_names))]
    text3d = {}
    for X in per_cam:  # cameras with the same 3D share one encoding
        if id(X) not in text3d:
            text3d[id(X)] = list(encode_blocks(prop.frames, X.reshape(F, -1)))  # chunks: never joined

    def one(ci: int) -> list[Path]:
        paths = annotation_paths(folder, trial, cam_names[ci])
        write_table(paths["Keypoint3D"], prop.frames, h3, None, encoded=text3d[id(per_cam[ci])], files=files)
        write_table(paths["Keypoint2D"], prop.frames, h2, prop.points2d[ci].reshape(F, -1), files=files)
        write_table(paths["BBox"], prop.frames, hb, prop.bbox[ci].reshape(F, -1), files=files)
        return [paths["Keypoint2D"], paths["Keypoint3D"], paths["BBox"]]

    written = []
    # two cameras at a time: one camera's encoding overlaps the other's writing and fsync
    with ThreadPoolExecutor(2) as pool:
        for cam, paths in zip(cam_names, pool.map(one, range(len(cam_names)))):
            written += paths
            if progress is not None:
                progress(cam)
    return written


def write_propagation_npz(path: str | Path, prop: Propagation, cam_names, provenance: dict | None = None,
                          files=None) -> Path:
    """Save a :class:`Propagation` as an uncompressed npz (fast to load), atomically.

    ``files``: a :class:`pop3d.atomic.FileSet` to stage it in (committed with the set).
    """
    with (atomic_write(path, "wb") if files is None else files.open(path, "wb")) as fh:
        np.savez(fh, points3d=prop.points3d, points2d=prop.points2d, visible=prop.visible, bbox=prop.bbox,
                 frames=prop.frames, birds=np.array(prop.birds), point_names=np.array(prop.point_names),
                 cameras=np.array(list(cam_names)), provenance=np.array(json.dumps(provenance or {})))
    return Path(path)


def read_propagation_npz(path: str | Path, checks: list | None = None) -> tuple[Propagation, list[str]]:
    """Load what :func:`write_propagation_npz` wrote: (Propagation, camera names).

    Read with :func:`pop3d.io.npz.load_npz` (one read per array, CRC checked, no unpickling).
    ``checks``: a list to map the large arrays instead (:func:`pop3d.io.npz.map_npz`: pages read
    when touched); their CRC check, ``verify(cancelled=None) -> bool`` raising FormatError, is
    appended to it for the caller to run later (the app: on its loader thread).

    Raises
    ------
    FormatError
        The file is not such an npz (a member missing or unreadable).
    """
    if checks is None:
        z = load_npz(path)
    else:
        mapped = map_npz(path)
        z = mapped.arrays
        checks.append(mapped.verify)
    missing = [k for k in ("birds", "point_names", "frames", "points3d", "points2d", "visible", "bbox",
                           "cameras") if k not in z]
    if missing:
        raise FormatError(path, f"not a pop3d propagation file: no {missing[0]!r} array")
    prop = Propagation(list(z["birds"].tolist()), list(z["point_names"].tolist()), z["frames"],
                       z["points3d"], z["points2d"], z["visible"], z["bbox"])
    return prop, list(z["cameras"].tolist())
