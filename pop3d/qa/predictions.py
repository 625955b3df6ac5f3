"""Read 2D detector predictions (DeepLabCut, SLEAP, 3D-POP layout) and map them to a sequence.

The file readers (DeepLabCut CSV/H5, SLEAP analysis H5 and ``.slp``, the 3D-POP
``Keypoint2D`` layout) live in :mod:`pop3d.qa.prediction_files` and are
re-exported here. Every reader returns a :class:`RawPredictions` (the file's own individuals and
body parts); :func:`map_predictions` maps those onto the sequence's birds and
keypoints (by name, by a mapping file, or by order for a single animal) and
stacks the cameras into :class:`Predictions` arrays.

Coordinates are taken as full-frame OpenCV pixels (pixel centres at integer
coordinates), which is what DeepLabCut and SLEAP write for full-frame videos.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pop3d.errors import FormatError, Pop3dError

from .lastaxis import all_finite
from .prediction_files import (RawPredictions, read_dlc_csv, read_dlc_h5, read_keypoint2d_csv,  # noqa: F401
                               read_prediction_file, read_sleap_h5, read_sleap_slp)

__all__ = ["RawPredictions", "Predictions", "read_prediction_file", "read_dlc_csv", "read_dlc_h5",
           "read_sleap_h5", "read_sleap_slp", "read_keypoint2d_csv", "read_mapping", "map_predictions",
           "find_camera_files", "load_predictions"]

_CAM = re.compile(r"cam(\d+)", re.IGNORECASE)


@dataclass
class Predictions:
    """Predictions of all cameras mapped onto a sequence.

    Attributes
    ----------
    points_px : (C, F, B, K, 2) float64, px, NaN = missing
    likelihood : (C, F, B, K) float64 in [0, 1]; 1 where the file gives none; NaN = missing
    cameras, birds, keypoints : tuple of str (C), (B), (K)
    sources : list of str, one per camera ("" where the camera has no file)
    problems : list of str
        Everything that did not map cleanly (unknown names, missing cameras, short files).
    """

    points_px: np.ndarray
    likelihood: np.ndarray
    cameras: tuple
    birds: tuple
    keypoints: tuple
    sources: list
    problems: list = field(default_factory=list)


def read_mapping(path) -> dict:
    """Read a YAML/JSON mapping file ``{individuals: {name: bird}, keypoints: {name: keypoint}}``."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise FormatError(path, f"cannot read the mapping file: {exc}") from None
    if not isinstance(data, dict) or not set(data) <= {"individuals", "keypoints"}:
        raise FormatError(path, "mapping must have only 'individuals' and 'keypoints' tables")
    for key in ("individuals", "keypoints"):
        if not isinstance(data.get(key, {}), dict):
            raise FormatError(path, f"'{key}' must map names to names", column=key)
    return {k: {str(a): str(b) for a, b in data.get(k, {}).items()} for k in ("individuals", "keypoints")}


def _match(names, targets, explicit: dict, what: str, problems: list, path) -> dict:
    """Map file names -> target index: explicit map, exact, case-insensitive, or without prefix."""
    lower = {t.lower(): i for i, t in enumerate(targets)}
    short = {t.split("_", 1)[1].lower(): i for i, t in enumerate(targets) if "_" in t}
    out = {}
    for j, n in enumerate(names):
        key = explicit.get(n, n)
        i = lower.get(str(key).lower(), short.get(str(key).lower()))
        if i is None:
            problems.append(f"{path.name}: {what} {n!r} matches none of the sequence's {what}s")
        elif i in out.values():
            problems.append(f"{path.name}: {what} {n!r} maps to {targets[i]!r} a second time; ignored")
        else:
            out[j] = i
    return out


def _map_individuals(raw: RawPredictions, birds, explicit: dict, problems: list) -> dict:
    """File individual index -> bird index."""
    inds = raw.individuals
    if len(inds) == 1 and inds[0] in ("", "single"):
        target = explicit.get(inds[0]) or explicit.get("*")
        if target is None:
            if len(birds) == 1:
                return {0: 0}
            raise Pop3dError(f"{raw.path}: a single-animal file for a sequence with {len(birds)} "
                             "birds; name its bird in a mapping file (individuals: {'*': BIRD})")
        return _match([target], birds, {}, "individual", problems, raw.path)
    if not _match(inds, birds, explicit, "individual", [], raw.path) and len(inds) == len(birds):
        problems.append(f"{raw.path.name}: no individual is named like a bird; "
                        "matched by order (give a mapping file to be sure)")
        return {i: i for i in range(len(birds))}
    return _match(inds, birds, explicit, "individual", problems, raw.path)


def _check_mapping_targets(mapping: dict, birds, keypoints) -> None:
    """A mapping may only name birds and keypoints the sequence has (Pop3dError otherwise)."""
    for key, targets, what in (("individuals", birds, "bird"), ("keypoints", keypoints, "keypoint")):
        known = {str(t).lower() for t in targets}
        known |= {str(t).split("_", 1)[1].lower() for t in targets if "_" in str(t)}
        bad = [v for v in mapping.get(key, {}).values() if str(v).lower() not in known]
        if bad:
            raise Pop3dError(f"the prediction mapping names {what} {bad[0]!r}, which the sequence "
                             f"does not have (it has: {', '.join(map(str, targets))})")


def map_predictions(raws: dict, cameras, birds, keypoints, n_frames: int,
                    mapping: dict | None = None) -> Predictions:
    """Stack per-camera raw predictions onto the sequence's cameras, birds and keypoints.

    Parameters
    ----------
    raws : dict camera name -> RawPredictions
    cameras, birds, keypoints : sequence of str (C), (B), (K)
    n_frames : int
        F, frames of the sequence; rows outside [0, F) are dropped, missing rows stay NaN.
    mapping : dict, optional
        As returned by :func:`read_mapping`.
    """
    mapping = mapping or {"individuals": {}, "keypoints": {}}
    _check_mapping_targets(mapping, birds, keypoints)
    C, B, K = len(cameras), len(birds), len(keypoints)
    placed = False
    problems, sources = [], []
    places: list[tuple | None] = [None] * C
    for c, cam in enumerate(cameras):
        raw = raws.get(cam)
        if raw is None:
            problems.append(f"camera {cam}: no prediction file")
            sources.append("")
            continue
        sources.append(str(raw.path))
        imap = _map_individuals(raw, list(birds), mapping["individuals"], problems)
        kmap = _match(raw.bodyparts, list(keypoints), mapping["keypoints"], "body part", problems,
                      raw.path)
        missing_k = sorted(set(range(K)) - set(kmap.values()))
        if missing_k:
            problems.append(f"{raw.path.name}: no prediction for keypoint(s) "
                            + ", ".join(keypoints[k] for k in missing_k))
        ok = (raw.frames >= 0) & (raw.frames < n_frames)
        if (~ok).any():
            problems.append(f"{raw.path.name}: {int((~ok).sum())} row(s) outside frames 0..{n_frames - 1} dropped")
        rows, frames = np.flatnonzero(ok), raw.frames[ok]
        if np.unique(frames).size < n_frames:
            problems.append(f"{raw.path.name}: predictions for {np.unique(frames).size} of {n_frames} frames")
        ii = np.array(list(imap), dtype=int)
        bb = np.array(list(imap.values()), dtype=int)
        jj = np.array(list(kmap), dtype=int)
        kk = np.array(list(kmap.values()), dtype=int)
        if ii.size and jj.size:
            placed = True
            places[c] = (raw, rows, frames, (ii, bb), (jj, kk))
        if not raw.has_likelihood:
            problems.append(f"{raw.path.name}: no likelihood column; predictions treated as confident")
    if not placed and any(sources):
        unmatched = [p for p in problems if "matches none" in p]
        raise Pop3dError("the predictions match none of the sequence's birds "
                         f"({', '.join(birds)}) or keypoints: "
                         + (unmatched[0] if unmatched else "no row inside the sequence's frames")
                         + "; give a mapping file (--mapping, see docs/qa.md)")
    pts, lik, never = _stack(places, n_frames, B, K)
    empty = [f"{cameras[c]}:{birds[b]}:{keypoints[k]}" for c, b, k in zip(*np.nonzero(never)) if sources[c]]
    if empty:
        problems.append(f"{len(empty)} all-NaN prediction column(s), e.g. {empty[0]}")
    return Predictions(pts, lik, tuple(cameras), tuple(birds), tuple(keypoints), sources, problems)


def _stack(places: list, n_frames: int, B: int, K: int):
    """The (C, F, B, K, 2) px and (C, F, B, K) likelihood arrays of :func:`map_predictions`, NaN
    where a camera has no prediction or a coordinate is not finite, and (C, B, K) bool: never
    predicted. ``places``: per camera, :func:`_place`'s arguments after ``pts, lik``, or None.

    Each camera is filled on its own thread, two at a time (numpy's fills and copies release
    the GIL; a camera writes only its own slice): the values of one camera after the other.
    """
    from concurrent.futures import ThreadPoolExecutor

    C = len(places)
    pts, lik = np.empty((C, n_frames, B, K, 2)), np.empty((C, n_frames, B, K))
    never = np.empty((C, B, K), bool)

    def one(c: int) -> None:
        pts[c].fill(np.nan)
        lik[c].fill(np.nan)
        if places[c] is not None:
            _place(pts[c], lik[c], *places[c])
        bad = ~all_finite(pts[c])
        pts[c][bad] = np.nan
        lik[c][bad] = np.nan
        never[c] = bad.all(axis=0)

    with ThreadPoolExecutor(2) as pool:
        list(pool.map(one, range(C)))
    return pts, lik, never


def _place(pts, lik, raw, rows, frames, birds, keypoints) -> None:
    """Copy one camera's rows into ``pts`` (F, B, K, 2) and ``lik`` (F, B, K): when row r is
    frame r (the usual), every (individual, body part) column in one copy; else one column at a
    time (slices, not a 3-index scatter of F x B x K points).

    ``birds``: (file individuals, birds) index arrays; ``keypoints``: (file body parts, keypoints).
    """
    (ii, bb), (jj, kk) = birds, keypoints
    every = rows.size == raw.frames.size and np.array_equal(frames, np.arange(frames.size))
    xy = raw.xy if rows.size == raw.frames.size else raw.xy[rows]
    conf = raw.likelihood if rows.size == raw.frames.size else raw.likelihood[rows]
    if not raw.has_likelihood:
        conf = np.where(np.isfinite(xy[..., 0]), 1.0, np.nan)
    if every:
        at = slice(0, frames.size)
        pts[at, bb[:, None], kk[None, :]] = xy[:, ii[:, None], jj[None, :]]
        lik[at, bb[:, None], kk[None, :]] = conf[:, ii[:, None], jj[None, :]]
        return
    for i, b in zip(ii, bb):
        for j, k in zip(jj, kk):
            pts[frames, b, k] = xy[:, i, j]
            lik[frames, b, k] = conf[:, i, j]


def find_camera_files(folder, cameras) -> dict:
    """Camera name -> prediction file in ``folder`` (by ``CamN`` in the file name)."""
    folder = Path(folder)
    out = {}
    wanted = {int(m.group(1)): c for c in cameras if (m := _CAM.search(c))}
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in (".csv", ".h5", ".hdf5", ".slp") or p.name.startswith("."):
            continue
        m = list(_CAM.finditer(p.stem))
        if not m:
            continue
        cam = wanted.get(int(m[-1].group(1)))
        if cam is None:
            continue
        if cam in out:
            raise Pop3dError(f"{folder}: two prediction files for {cam}: {out[cam].name}, {p.name}")
        out[cam] = p
    return out


def load_predictions(path, cameras, birds, keypoints, n_frames: int, mapping=None,
                     camera: str | None = None) -> Predictions:
    """Read a folder of per-camera files or one file and map it onto a sequence.

    Parameters
    ----------
    path : str or Path
        Folder (files named with ``CamN``) or one file.
    cameras, birds, keypoints : sequence of str
    n_frames : int
    mapping : str, Path or dict, optional
        Mapping file or its content.
    camera : str, optional
        Camera of a single file whose name has no ``CamN``.
    """
    path = Path(path)
    if isinstance(mapping, (str, Path)):
        mapping = read_mapping(mapping)
    if path.is_dir():
        files = find_camera_files(path, cameras)
        if not files:
            raise Pop3dError(f"{path}: no prediction file named with a camera (e.g. *-Cam1-*.csv)")
    elif path.is_file():
        if camera is None:
            m = list(_CAM.finditer(path.stem))
            hits = [c for c in cameras if m and _CAM.search(c)
                    and int(_CAM.search(c).group(1)) == int(m[-1].group(1))]
            if not hits and len(cameras) != 1:
                raise Pop3dError(f"{path}: cannot tell the camera from the file name; pass camera=")
            camera = hits[0] if hits else cameras[0]
        files = {camera: path}
    else:
        raise Pop3dError(f"{path}: predictions not found")
    return map_predictions(_read_files(files, birds, keypoints), cameras, birds, keypoints, n_frames, mapping)


def _read_files(files: dict, birds, keypoints) -> dict:
    """Camera name -> RawPredictions of each file, two files read at a time (pandas' C parser
    releases the GIL while it tokenises and converts numbers; h5py serialises itself).
    The values, and the error raised for a bad file (the first in ``files`` order), are those
    of reading one file after the other."""
    from concurrent.futures import ThreadPoolExecutor

    if len(files) < 2:
        return {cam: read_prediction_file(p, birds, keypoints) for cam, p in files.items()}
    with ThreadPoolExecutor(2) as pool:
        jobs = {cam: pool.submit(read_prediction_file, p, birds, keypoints) for cam, p in files.items()}
        return {cam: job.result() for cam, job in jobs.items()}
