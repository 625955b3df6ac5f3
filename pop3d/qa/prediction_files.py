"""Read 2D detector prediction files: DeepLabCut, SLEAP and the 3D-POP layout.

Formats: DeepLabCut CSV (single/multi-animal, row labels in one or three
columns) and H5 (pandas table or fixed format, read with h5py only), SLEAP
analysis H5 (any ``dims`` order) and ``.slp`` (sleap-io, optional), and the
3D-POP ``Keypoint2D`` CSV layout. HDF5 files are parsed in a child process
(:mod:`pop3d.guard`) so a corrupt file cannot crash pop3d; nothing is unpickled.
Every reader returns a :class:`RawPredictions` (the file's own individuals and
body parts); :mod:`pop3d.qa.predictions` maps them onto a sequence.

Coordinates are taken as full-frame OpenCV pixels (pixel centres at integer
coordinates), which is what DeepLabCut and SLEAP write for full-frame videos.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pop3d.errors import FormatError, Pop3dError

__all__ = ["RawPredictions", "read_prediction_file", "read_dlc_csv", "read_dlc_h5", "read_sleap_h5",
           "read_sleap_slp", "read_keypoint2d_csv"]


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


_HEADER_NAMES = ("scorer", "individuals", "bodyparts", "coords")
_FIRST_DIGITS = re.compile(r"\D*(\d+)")


def _frame_numbers(index: list | np.ndarray, path) -> np.ndarray:
    """Video frame numbers from DLC row labels.

    The last index level is an int or an image name (``img0012.png``, or
    ``labeled-data/<video>/img0012.png`` in one or three columns): the first
    run of digits in the file name is the 0-based video frame.
    """
    if isinstance(index, np.ndarray) and index.dtype.kind in "iu":
        return index.astype(np.int64)
    out = np.empty(len(index), dtype=np.int64)
    for i, row in enumerate(index):
        v = row[-1] if isinstance(row, tuple) else row
        if isinstance(v, (int, np.integer)):
            out[i] = int(v)
            continue
        m = _FIRST_DIGITS.match(str(v).replace("\\", "/").rsplit("/", 1)[-1])
        if m is None or len(m.group(1)) > 12:
            raise FormatError(path, f"cannot read a frame number from row label {v!r}")
        out[i] = int(m.group(1))
    return out


def _from_dlc_table(columns: list, level_names: list, index: list | np.ndarray, values: np.ndarray,
                    path) -> RawPredictions:
    """DLC columns ([scorer,] [individuals,] bodyparts, coords) -> RawPredictions.

    Parameters
    ----------
    columns : list of M tuples of str, one entry per column level
    level_names : list of str, names of the column levels ("" if unnamed)
    index : list of N row labels (tuples), or (N,) int frame numbers
    values : (N, M) float64, NaN = missing
    """
    path = Path(path)
    if not columns or len({len(c) for c in columns}) != 1 or len(columns[0]) < 2:
        raise FormatError(path, "not a DeepLabCut table (columns are not scorer/bodyparts/coords)")
    n_lev = len(columns[0])
    names = [str(n).lower() for n in level_names] if len(level_names) == n_lev else [""] * n_lev
    if not {"bodyparts", "coords"} <= set(names):  # unnamed levels: DLC's own order
        names = list(_HEADER_NAMES[-n_lev:]) if n_lev <= 4 else names
    if not {"bodyparts", "coords"} <= set(names):
        raise FormatError(path, f"column levels {level_names} have no 'bodyparts'/'coords'")
    coords = [c[names.index("coords")] for c in columns]
    parts = [c[names.index("bodyparts")] for c in columns]
    inds = [c[names.index("individuals")] for c in columns] if "individuals" in names \
        else [""] * len(columns)
    individuals, bodyparts = list(dict.fromkeys(inds)), list(dict.fromkeys(parts))
    frames = _frame_numbers(index, path)
    if values.shape != (len(frames), len(columns)):
        raise FormatError(path, f"{values.shape} values for {len(frames)} rows x {len(columns)} columns")
    if list(zip(inds, parts, coords)) == [(i, j, c) for i in individuals for j in bodyparts
                                          for c in ("x", "y", "likelihood")]:
        # DeepLabCut's own layout: x, y, likelihood of each (individual, body part) in order: views
        # (of the transposed values: no copy of the F-ordered values pandas gives)
        v = np.moveaxis(values.T.reshape(len(individuals), len(bodyparts), 3, len(frames)), -1, 0)
        return RawPredictions(frames, individuals, bodyparts, v[..., :2], v[..., 2], path, True)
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
    return RawPredictions(frames, individuals, bodyparts, xy, lik, path, has_lik)


def _csv_head(path, n: int = 4) -> list:
    """The first ``n`` rows of a CSV (UTF-8, BOM allowed); FormatError on bad text or fields."""
    import csv
    import itertools

    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            return list(itertools.islice(csv.reader(fh), n))
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text (byte {exc.start})") from None
    except csv.Error as exc:
        raise FormatError(path, f"not a readable CSV ({exc})") from None


def read_dlc_csv(path) -> RawPredictions:
    """Read a DeepLabCut CSV.

    Header rows ``scorer``, optional ``individuals``, ``bodyparts``, ``coords``;
    row labels in one column (``img0012.png``, a frame number, or the path
    ``labeled-data/<video>/img0012.png``) or in three (DeepLabCut's
    ``CollectedData`` layout: ``labeled-data``, video, image). Empty cells are NaN.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    RawPredictions
    """
    path = Path(path)
    head = _csv_head(path)
    if not head or not head[0] or head[0][0].strip().lower() != "scorer":
        raise FormatError(path, "not a DeepLabCut CSV: the first cell is not 'scorer'", line=1)
    n_head = 0
    while n_head < len(head) and head[n_head] and \
            head[n_head][0].strip().lower() in _HEADER_NAMES[n_head:]:
        n_head += 1
    head = head[:n_head]
    level_names = [r[0].strip().lower() for r in head]
    if level_names[-1] != "coords" or "bodyparts" not in level_names:
        raise FormatError(path, "the header rows must be scorer, [individuals,] bodyparts, coords",
                          line=n_head)
    first, width = head[0], len(head[0])
    n_idx = 1
    while n_idx < width and not first[n_idx].strip():
        n_idx += 1
    if n_idx >= width or any(len(r) != width for r in head):
        raise FormatError(path, "the header rows have different lengths or no data column", line=1)
    columns = [tuple(r[c].strip() for r in head) for c in range(n_idx, width)]
    index, values = _csv_body(path, n_head, n_idx, width)
    return _from_dlc_table(columns, level_names, index, values, path)


def _csv_body(path, n_head: int, n_idx: int, width: int) -> tuple[list | np.ndarray, np.ndarray]:
    """Row labels (N tuples of str, or (N,) int64 frame numbers when the one label column is
    plain digits) and (N, width - n_idx) float64 values (empty = NaN).

    Read with the values typed float64 up front (no type inference); a file that does not
    parse that way is read again by :func:`_csv_body_checked`, which names the bad cell.
    """
    dtype: dict = {i: str for i in range(n_idx)}
    dtype.update({i: np.float64 for i in range(n_idx, width)})
    try:
        body = pd.read_csv(path, header=None, skiprows=n_head, encoding="utf-8-sig", engine="c",
                           dtype=dtype, index_col=0 if n_idx == 1 else None)
    except (ValueError, TypeError, IndexError, KeyError, UnicodeDecodeError, pd.errors.ParserError, OverflowError):
        # (pandas' index_col raises IndexError on some malformed rows): the checked reader names the problem
        return _csv_body_checked(path, n_head, n_idx, width)
    first = 0 if n_idx == 1 else n_idx               # one label column: the index, not a column
    if body.shape[1] != width - n_idx + first or any(body[c].dtype != np.float64 for c in body.columns[first:]):
        return _csv_body_checked(path, n_head, n_idx, width)
    if n_idx == 1:  # the values are one float64 block: taken as they are, (N, M) F-ordered, no copy
        frames = _digit_labels(body.index)
        values = body.to_numpy(dtype=np.float64, copy=False)
        if frames is None:
            return [(v,) for v in body.index.to_series().fillna("").astype(str)], values
        return frames, values
    labels = body.iloc[:, :n_idx].fillna("").astype(str)
    return list(labels.itertuples(index=False, name=None)), body.iloc[:, n_idx:].to_numpy(np.float64)


def _digit_labels(col) -> np.ndarray | None:
    """(N,) int64 when every row label is 1-12 ASCII digits (a frame number), else None."""
    labels = np.asarray(col.to_numpy(dtype=object, na_value=""), dtype=str)
    if not labels.size or np.char.str_len(labels).max() > 12:
        return None
    try:
        ascii_ = labels.astype(np.bytes_)
    except UnicodeEncodeError:
        return None
    return ascii_.astype(np.int64) if np.char.isdigit(ascii_).all() else None


def _csv_body_checked(path, n_head: int, n_idx: int, width: int) -> tuple[list, np.ndarray]:
    """:func:`_csv_body` with type inference: a cell that is not a number raises a
    :class:`FormatError` naming its line and column."""
    try:
        body = pd.read_csv(path, header=None, skiprows=n_head, encoding="utf-8-sig", engine="c",
                           dtype={i: str for i in range(n_idx)})
    except pd.errors.EmptyDataError:
        return [], np.zeros((0, width - n_idx))
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError, OverflowError) as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise FormatError(path, f"not a readable DeepLabCut CSV ({msg[:200]})") from None
    if body.shape[1] != width:
        raise FormatError(path, f"the data rows have {body.shape[1]} fields, the header has {width}",
                          line=n_head + 1)
    labels = body.iloc[:, :n_idx].fillna("").astype(str)
    index = list(labels.itertuples(index=False, name=None))
    vals = body.iloc[:, n_idx:]
    for c in [c for c in vals.columns if vals[c].dtype.kind not in "fiub"]:
        conv = pd.to_numeric(vals[c], errors="coerce")
        bad = np.flatnonzero(conv.isna().to_numpy() & vals[c].notna().to_numpy())
        if bad.size:
            raise FormatError(path, f"{str(vals[c].iloc[bad[0]])[:40]!r} is not a number",
                              line=n_head + int(bad[0]) + 1, column=int(c) + 1)
        vals[c] = conv
    return index, vals.to_numpy(dtype=np.float64)


def read_dlc_h5(path) -> RawPredictions:
    """Read a DeepLabCut H5 (pandas table or fixed format, key ``df_with_missing`` or the only one).

    Read with h5py in a child process (:mod:`pop3d.io.h5tables`, :func:`pop3d.guard.guarded`):
    never pandas or PyTables, which unpickle data from the file.
    """
    from pop3d.guard import guarded
    from pop3d.io.h5tables import check_hdf5, read_pandas_table

    path = check_hdf5(path)
    t = guarded(read_pandas_table, path, what="HDF5 file")
    return _from_dlc_table(t["columns"], t["level_names"], t["index"], t["values"], path)


def read_sleap_h5(path) -> RawPredictions:
    """Read a SLEAP analysis H5 (``tracks``, ``point_scores``, ``node_names``, ``track_names``).

    Any axis order: the ``dims`` attribute of sleap-io's files (presets
    "matlab" and "standard"), else SLEAP's own layouts (``transpose`` true:
    (tracks, 2, nodes, frames); false: (frames, nodes, 2, tracks)).
    Read with h5py in a child process.
    """
    from pop3d.guard import guarded
    from pop3d.io.h5tables import check_hdf5, read_sleap_analysis

    path = check_hdf5(path)
    d = guarded(read_sleap_analysis, path, what="HDF5 file")
    xy = d["tracks"].transpose(3, 0, 2, 1)                    # (F, I, J, 2)
    scores = d["scores"]
    lik = scores.transpose(2, 0, 1) if scores is not None else np.where(np.isfinite(xy[..., 0]), 1.0, np.nan)
    n_ind = xy.shape[1]
    names = d["names"] if len(d["names"]) == n_ind else [f"track_{i}" for i in range(n_ind)]
    frames = np.arange(xy.shape[0], dtype=np.int64)
    return RawPredictions(frames, names, d["nodes"], xy, lik, path, scores is not None)


def _slp_arrays(path) -> dict:
    """(child process) A SLEAP ``.slp`` through sleap-io, as plain arrays."""
    import sleap_io as sio

    labels = sio.load_slp(str(path))
    if not labels.videos or not labels.skeletons:
        raise FormatError(path, "the SLEAP file has no video or no skeleton")
    if len(labels.videos) > 1:
        raise FormatError(path, f"the SLEAP file has {len(labels.videos)} videos; pop3d reads one "
                                "camera per file")
    arr = np.asarray(labels.numpy(untracked=not labels.tracks, return_confidence=True),
                     dtype=np.float64)                        # (F, I, J, 3)
    names = [t.name for t in labels.tracks] if labels.tracks else [""] * arr.shape[1]
    return {"xy": arr[..., :2], "scores": arr[..., 2], "names": [str(n) for n in names],
            "nodes": [str(n) for n in labels.skeletons[0].node_names]}


def read_sleap_slp(path) -> RawPredictions:
    """Read a SLEAP ``.slp`` labels/predictions file with sleap-io (``pip install pop3d[sleap]``).

    One video per file; tracked instances by track name (untracked: one
    individual per instance slot, named ""). Parsed in a child process.
    """
    from pop3d.guard import guarded
    from pop3d.io.h5tables import check_hdf5

    try:
        import sleap_io  # noqa: F401
    except ImportError:
        raise Pop3dError(f"{path}: reading SLEAP .slp files needs sleap-io: "
                         "pip install pop3d[sleap]") from None
    path = check_hdf5(path)
    d = guarded(_slp_arrays, path, what="SLEAP file")
    xy, scores = d["xy"], d["scores"]
    names = d["names"] if len(d["names"]) > 1 or d["names"] != [""] else [""]
    if names.count("") > 1:
        names = [f"instance_{i}" for i in range(len(names))]
    frames = np.arange(xy.shape[0], dtype=np.int64)
    return RawPredictions(frames, names, d["nodes"], xy, scores, path, True)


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
    try:
        df = pd.read_csv(path, encoding="utf-8-sig")
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise FormatError(path, f"not a readable CSV ({type(exc).__name__}: "
                                f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    df = df.loc[:, [c for c in df.columns if c and not str(c).startswith("Unnamed")]]
    if "frame" not in df.columns:
        raise FormatError(path, "no 'frame' column", column="frame")
    try:
        frames = df["frame"].to_numpy(dtype=np.int64)
        df = df.drop(columns="frame").apply(pd.to_numeric, errors="raise")
    except (ValueError, TypeError) as exc:
        raise FormatError(path, f"a cell is not a number ({exc})") from None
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
    if suffix == ".slp":
        return read_sleap_slp(path)
    if suffix in (".h5", ".hdf5", ".hdf"):
        return read_sleap_h5(path) if _is_sleap_analysis(path) else read_dlc_h5(path)
    if suffix == ".csv":
        try:
            with open(path, encoding="utf-8-sig") as fh:
                first = fh.readline(4096).split(",")[0].strip().lower()
        except UnicodeDecodeError:
            raise FormatError(path, "not UTF-8 text", line=1) from None
        if first == "scorer":
            return read_dlc_csv(path)
        return read_keypoint2d_csv(path, birds, point_names)
    raise FormatError(path, f"unknown prediction file type {suffix!r} (want .csv, .h5, .slp)")


def _is_sleap_analysis(path) -> bool:
    """Whether an HDF5 file has SLEAP's ``tracks`` dataset (checked in a child process)."""
    from pop3d.guard import guarded
    from pop3d.io.h5tables import check_hdf5, has_dataset

    return guarded(has_dataset, check_hdf5(path), "tracks", what="HDF5 file")
