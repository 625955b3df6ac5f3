"""Read 2D detector predictions (DeepLabCut, SLEAP, 3D-POP layout) and map them to a sequence.

Every reader returns a :class:`RawPredictions` (the file's own individuals and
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
import pandas as pd

from pop3d.errors import FormatError, Pop3dError

__all__ = ["RawPredictions", "Predictions", "read_prediction_file", "read_dlc_csv", "read_dlc_h5",
           "read_sleap_h5", "read_keypoint2d_csv", "read_mapping", "map_predictions",
           "find_camera_files", "load_predictions"]

_CAM = re.compile(r"cam(\d+)", re.IGNORECASE)


@dataclass
class RawPredictions:
    """One file's predictions in its own naming.

    Attributes
    ----------
    frames : (F',) int64
        0-based video frame of each row.
    individuals : list of str
        I names ("" for a single-animal file).
    bodyparts : list of str
        J body-part names.
    xy : (F', I, J, 2) float64, px, NaN = missing
    likelihood : (F', I, J) float64, NaN = missing or not given
    path : Path
    has_likelihood : bool
    """

    frames: np.ndarray
    individuals: list
    bodyparts: list
    xy: np.ndarray
    likelihood: np.ndarray
    path: Path
    has_likelihood: bool = True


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


def _frame_numbers(index, path) -> np.ndarray:
    """Video frame numbers from a DLC index (ints, or image names ending in digits)."""
    if isinstance(index, pd.MultiIndex):
        index = index.get_level_values(-1)
    values = list(index)
    try:
        return np.asarray(values, dtype=np.int64)
    except (TypeError, ValueError):
        pass
    out = []
    for v in values:
        m = re.search(r"(\d+)\D*$", str(v))
        if m is None:
            raise FormatError(path, f"cannot read a frame number from row label {v!r}")
        out.append(int(m.group(1)))
    return np.asarray(out, dtype=np.int64)


def _from_dlc_frame(df: pd.DataFrame, path) -> RawPredictions:
    """DLC table (MultiIndex columns [scorer,] [individuals,] bodyparts, coords)."""
    cols = df.columns
    names = [n.lower() if n else "" for n in cols.names]
    if "coords" in names:
        coords = cols.get_level_values(names.index("coords"))
    else:
        coords = cols.get_level_values(-1)
    parts = cols.get_level_values(names.index("bodyparts") if "bodyparts" in names else -2)
    if "individuals" in names:
        inds = cols.get_level_values(names.index("individuals"))
    else:
        inds = pd.Index([""] * len(cols))
    individuals = list(dict.fromkeys(inds))
    bodyparts = list(dict.fromkeys(parts))
    frames = _frame_numbers(df.index, path)
    values = df.to_numpy(dtype=np.float64, na_value=np.nan)
    xy = np.full((len(frames), len(individuals), len(bodyparts), 2), np.nan)
    lik = np.full(xy.shape[:3], np.nan)
    i_of = {n: i for i, n in enumerate(individuals)}
    j_of = {n: j for j, n in enumerate(bodyparts)}
    has_lik = False
    for c, (ind, part, coord) in enumerate(zip(inds, parts, coords)):
        i, j = i_of[ind], j_of[part]
        if coord == "x":
            xy[:, i, j, 0] = values[:, c]
        elif coord == "y":
            xy[:, i, j, 1] = values[:, c]
        elif coord in ("likelihood", "score", "confidence"):
            lik[:, i, j] = values[:, c]
            has_lik = True
    return RawPredictions(frames, individuals, bodyparts, xy, lik, Path(path), has_lik)


def read_dlc_csv(path) -> RawPredictions:
    """Read a DeepLabCut CSV (single-animal: 3 header rows; multi-animal: 4).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    RawPredictions
    """
    path = Path(path)
    with open(path, encoding="utf-8") as fh:
        heads = [fh.readline().split(",")[0].strip().lower() for _ in range(4)]
    if heads[0] != "scorer":
        raise FormatError(path, "not a DeepLabCut CSV: the first cell is not 'scorer'", line=1)
    n_head = 4 if heads[1] == "individuals" else 3
    try:
        df = pd.read_csv(path, header=list(range(n_head)), index_col=0)
    except (ValueError, pd.errors.ParserError) as exc:
        raise FormatError(path, f"cannot parse the DeepLabCut header: {exc}") from None
    names = ["scorer", "individuals", "bodyparts", "coords"] if n_head == 4 else \
        ["scorer", "bodyparts", "coords"]
    df.columns = df.columns.set_names(names)
    return _from_dlc_frame(df, path)


def read_dlc_h5(path) -> RawPredictions:
    """Read a DeepLabCut H5 (pandas HDF, key ``df_with_missing`` or the only key)."""
    path = Path(path)
    try:
        with pd.HDFStore(path, mode="r") as store:
            keys = store.keys()
            key = "/df_with_missing" if "/df_with_missing" in keys else (keys[0] if keys else None)
            if key is None:
                raise FormatError(path, "the HDF file holds no table")
            df = store[key]
    except (OSError, KeyError, TypeError) as exc:
        raise FormatError(path, f"cannot read the DeepLabCut H5 file: {exc}") from None
    if not isinstance(df.columns, pd.MultiIndex):
        raise FormatError(path, "not a DeepLabCut table (columns are not scorer/bodyparts/coords)")
    return _from_dlc_frame(df, path)


def _decode(names) -> list:
    return [n.decode() if isinstance(n, bytes) else str(n) for n in names]


def read_sleap_h5(path) -> RawPredictions:
    """Read a SLEAP analysis H5 (``tracks``, ``point_scores``, ``node_names``, ``track_names``).

    ``tracks`` is stored as (tracks, 2, nodes, frames) by SLEAP's default
    (MATLAB-compatible) export, or (frames, nodes, 2, tracks); both are accepted.
    """
    import h5py

    path = Path(path)
    with h5py.File(path, "r") as f:
        if "tracks" not in f or "node_names" not in f:
            raise FormatError(path, "not a SLEAP analysis file (no 'tracks'/'node_names')")
        tracks = f["tracks"][()].astype(np.float64)
        nodes = _decode(f["node_names"][()])
        names = _decode(f["track_names"][()]) if "track_names" in f else []
        scores = f["point_scores"][()].astype(np.float64) if "point_scores" in f else None
    J = len(nodes)
    if tracks.ndim != 4:
        raise FormatError(path, f"'tracks' has shape {tracks.shape}, expected 4 dimensions")
    if tracks.shape[1] == 2 and tracks.shape[2] == J:
        xy = tracks.transpose(3, 0, 2, 1)                  # (F, I, J, 2)
        lik = scores.transpose(2, 0, 1) if scores is not None else None
    elif tracks.shape[2] == 2 and tracks.shape[1] == J:
        xy = tracks.transpose(0, 3, 1, 2)
        lik = scores.transpose(0, 2, 1) if scores is not None else None
    else:
        raise FormatError(path, f"'tracks' shape {tracks.shape} does not fit {J} nodes")
    n_ind = xy.shape[1]
    names = names if len(names) == n_ind else [f"track_{i}" for i in range(n_ind)]
    if lik is None:
        lik = np.where(np.isfinite(xy[..., 0]), 1.0, np.nan)
    frames = np.arange(xy.shape[0], dtype=np.int64)
    return RawPredictions(frames, names, nodes, xy, lik, path, scores is not None)


def read_keypoint2d_csv(path, birds, point_names) -> RawPredictions:
    """Read a CSV in the 3D-POP ``Keypoint2D`` layout (``<bird>_<point>_x/_y[/_likelihood]``).

    Parameters
    ----------
    path : str or Path
    birds : sequence of str
        Bird IDs the columns may use.
    point_names : sequence of str
        Point names (keypoints, optionally markers) the columns may use.
    """
    path = Path(path)
    df = pd.read_csv(path)
    df = df.loc[:, [c for c in df.columns if c and not str(c).startswith("Unnamed")]]
    if "frame" not in df.columns:
        raise FormatError(path, "no 'frame' column", column="frame")
    frames = df["frame"].to_numpy(dtype=np.int64)
    birds, parts = list(birds), list(point_names)
    xy = np.full((len(frames), len(birds), len(parts), 2), np.nan)
    lik = np.full(xy.shape[:3], np.nan)
    has_lik = False
    for bi, b in enumerate(birds):
        for j, p in enumerate(parts):
            for k, coord in enumerate(("x", "y")):
                col = f"{b}_{p}_{coord}"
                if col in df.columns:
                    xy[:, bi, j, k] = df[col].to_numpy(dtype=np.float64)
            col = f"{b}_{p}_likelihood"
            if col in df.columns:
                lik[:, bi, j] = df[col].to_numpy(dtype=np.float64)
                has_lik = True
    if not np.isfinite(xy).any():
        raise FormatError(path, "no column matches <bird>_<point>_x for the sequence's birds/points")
    return RawPredictions(frames, birds, parts, xy, lik, path, has_lik)


def read_prediction_file(path, birds=(), point_names=()) -> RawPredictions:
    """Read any supported prediction file, choosing the reader from its content."""
    path = Path(path)
    if not path.is_file():
        raise Pop3dError(f"{path}: prediction file not found")
    suffix = path.suffix.lower()
    if suffix in (".h5", ".hdf5", ".hdf"):
        import h5py

        with h5py.File(path, "r") as f:
            sleap = "tracks" in f
        return read_sleap_h5(path) if sleap else read_dlc_h5(path)
    if suffix == ".csv":
        with open(path, encoding="utf-8") as fh:
            first = fh.readline().split(",")[0].strip().lower()
        if first == "scorer":
            return read_dlc_csv(path)
        return read_keypoint2d_csv(path, birds, point_names)
    raise FormatError(path, f"unknown prediction file type {suffix!r} (want .csv, .h5)")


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
    C, B, K = len(cameras), len(birds), len(keypoints)
    pts = np.full((C, n_frames, B, K, 2), np.nan)
    lik = np.full((C, n_frames, B, K), np.nan)
    problems, sources = [], []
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
            sub = raw.xy[rows][:, ii][:, :, jj]
            pts[c, frames[:, None, None], bb[None, :, None], kk[None, None, :]] = sub
            lsub = raw.likelihood[rows][:, ii][:, :, jj]
            if not raw.has_likelihood:
                lsub = np.where(np.isfinite(sub[..., 0]), 1.0, np.nan)
            lik[c, frames[:, None, None], bb[None, :, None], kk[None, None, :]] = lsub
        if not raw.has_likelihood:
            problems.append(f"{raw.path.name}: no likelihood column; predictions treated as confident")
    bad = ~np.isfinite(pts).all(-1)
    pts[bad] = np.nan
    lik[bad] = np.nan
    empty = [f"{cameras[c]}:{birds[b]}:{keypoints[k]}" for c, b, k in
             zip(*np.nonzero(bad.all(axis=1))) if sources[c]]
    if empty:
        problems.append(f"{len(empty)} all-NaN prediction column(s), e.g. {empty[0]}")
    return Predictions(pts, lik, tuple(cameras), tuple(birds), tuple(keypoints), sources, problems)


def find_camera_files(folder, cameras) -> dict:
    """Camera name -> prediction file in ``folder`` (by ``CamN`` in the file name)."""
    folder = Path(folder)
    out = {}
    wanted = {int(m.group(1)): c for c in cameras if (m := _CAM.search(c))}
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in (".csv", ".h5", ".hdf5") or p.name.startswith("."):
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
    raws = {cam: read_prediction_file(p, birds, keypoints) for cam, p in files.items()}
    return map_predictions(raws, cameras, birds, keypoints, n_frames, mapping)
