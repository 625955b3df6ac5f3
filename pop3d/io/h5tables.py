"""pandas/PyTables HDF5 tables (DeepLabCut ``.h5``) and SLEAP analysis files, read with h5py only.

pandas (``HDFStore``/``read_hdf``) and PyTables unpickle object columns and
attributes, so they never open an input file. This module reads the two layouts
pandas writes, with h5py:

* **table** (``format="table"``, DeepLabCut's predictions): a compound dataset
  ``<key>/table`` with the field ``index`` (or the index columns listed in
  ``index_cols``) and ``values_block_<n>`` (rows x block columns). The column
  labels exist only as pickles in attributes (``non_index_axes``,
  ``values_block_<n>_kind``, level names in ``info``); they are decoded with the
  restricted loader in plain mode (lists, tuples, strings, numbers only).
* **fixed** (the default, DeepLabCut's ``CollectedData``): ``axis0`` (columns)
  and ``axis1`` (rows), each either one array or ``axisN_level<i>`` /
  ``axisN_label<i>`` pairs for a MultiIndex, and ``block<n>_values`` with
  ``block<n>_items``.

Object (pickled) columns or index values are refused. Every reader here returns
plain values and numeric arrays, so it can run in a child process
(:func:`pop3d.guard.guarded`) that a crash in HDF5 cannot take down.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..pickles import loads_pickle

__all__ = ["HDF5_SIGNATURE", "check_hdf5", "has_dataset", "read_pandas_table", "read_sleap_analysis"]

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_MAX_CELLS = 200_000_000  # 1.6 GB of float64: more is not a predictions file


def check_hdf5(path: str | Path) -> Path:
    """Refuse a missing file or one without the HDF5 signature (at 0, 512, 1024, ...)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
            size = path.stat().st_size
            offset = 512
            while head != HDF5_SIGNATURE and offset + 8 <= min(size, 1 << 20):
                fh.seek(offset)
                head = fh.read(8)
                offset *= 2
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except IsADirectoryError:
        raise FormatError(path, "is a folder, not an HDF5 file") from None
    if head != HDF5_SIGNATURE:
        raise FormatError(path, "not an HDF5 file (no HDF5 signature)")
    return path


def has_dataset(path: str | Path, name: str) -> bool:
    """Whether the HDF5 file has a dataset ``name`` (FormatError if it cannot be opened)."""
    import h5py  # deferred: +0.1 s, and the parse runs in a guarded child (pop3d.guard)

    path = check_hdf5(path)
    try:
        with h5py.File(path, "r") as f:
            return isinstance(f.get(name), h5py.Dataset)
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise FormatError(path, f"cannot read this HDF5 file ({type(exc).__name__}: {exc})") from None


def _text(value, path, field: str) -> str:
    if isinstance(value, (bytes, np.bytes_)):
        try:
            return bytes(value).decode("utf-8")
        except UnicodeDecodeError:
            raise FormatError(path, "text is not UTF-8", column=field) from None
    if isinstance(value, (str, np.str_)):
        return str(value)
    raise FormatError(path, f"expected text, got {type(value).__name__}", column=field)


def _attr_pickle(node, name: str, path):
    """A PyTables pickled attribute, decoded with the restricted loader (plain values)."""
    if name not in node.attrs:
        raise FormatError(path, f"attribute {name!r} is missing", column=f"{node.name}.{name}")
    raw = node.attrs[name]
    if not isinstance(raw, (bytes, np.bytes_)):
        raise FormatError(path, f"attribute {name!r} is not a pickle", column=f"{node.name}.{name}")
    return loads_pickle(bytes(raw), f"{path}, attribute {node.name}.{name}", plain=True)


def _labels(value, path, field: str) -> list:
    """Column labels: each a tuple of str (one per level)."""
    if not isinstance(value, (list, tuple)):
        raise FormatError(path, "column labels are not a list", column=field)
    out = []
    for v in value:
        items = v if isinstance(v, tuple) else (v,)
        if not all(isinstance(x, (str, int, float)) for x in items):
            raise FormatError(path, "column labels must be text or numbers", column=field)
        out.append(tuple(str(x) for x in items))
    return out


def _numeric(ds, path, field: str) -> np.ndarray:
    import h5py  # deferred: +0.1 s, and the parse runs in a guarded child (pop3d.guard)

    if not isinstance(ds, h5py.Dataset):
        raise FormatError(path, "expected a dataset", column=field)
    if ds.dtype.kind not in "biuf" or ds.size > _MAX_CELLS:
        raise FormatError(path, f"expected numbers, got {ds.dtype} x {ds.size}", column=field)
    return ds[()].astype(np.float64)


def _index_values(arr: np.ndarray, path, field: str) -> list:
    if arr.dtype.kind in "iu":
        return [int(v) for v in arr]
    if arr.dtype.kind == "S":
        return [_text(v, path, field) for v in arr]
    if arr.dtype.kind == "f":
        return [float(v) for v in arr]
    raise FormatError(path, f"row labels of type {arr.dtype} are not read (object/pickled data is "
                            "refused)", column=field)


def _table_layout(f, group, path) -> dict:
    table = group["table"]
    fields = table.dtype.names or ()
    if table.dtype.hasobject or not fields:
        raise FormatError(path, "the table has no fields", column=table.name)
    if table.size > _MAX_CELLS:
        raise FormatError(path, f"the table has {table.size} rows", column=table.name)
    blocks = _attr_pickle(group, "values_cols", path) if "values_cols" in group.attrs else \
        [n for n in fields if n.startswith("values_block_")]
    data = table[()]
    columns, values = [], []
    for b in blocks:
        if not isinstance(b, str) or b not in fields:
            raise FormatError(path, f"values block {b!r} is not a table field", column=table.name)
        block = data[b]
        if block.dtype.kind not in "biuf":
            raise FormatError(path, f"block {b} holds {block.dtype}, not numbers", column=b)
        block = block.reshape(len(data), -1).astype(np.float64)
        names = _labels(_attr_pickle(table, f"{b}_kind", path), path, f"{b}_kind")
        if len(names) != block.shape[1]:
            raise FormatError(path, f"{len(names)} column labels for {block.shape[1]} columns", column=b)
        columns += names
        values.append(block)
    index_cols = _attr_pickle(group, "index_cols", path) if "index_cols" in group.attrs else [(0, "index")]
    rows = []
    for item in index_cols:
        name = item[1] if isinstance(item, (list, tuple)) and len(item) == 2 else None
        if not isinstance(name, str) or name not in fields:
            raise FormatError(path, f"index column {name!r} is not a table field", column=table.name)
        rows.append(_index_values(data[name], path, name))
    info = _attr_pickle(group, "info", path) if "info" in group.attrs else {}
    level_names = info.get(1, {}).get("names") if isinstance(info, dict) and isinstance(info.get(1), dict) else None
    return {"values": np.concatenate(values, axis=1) if values else np.zeros((len(data), 0)),
            "columns": columns, "level_names": _level_names(level_names, columns),
            "index": _compact_index([tuple(r) for r in zip(*rows)] if rows else [])}


def _level_names(names, columns) -> list:
    n = len(columns[0]) if columns else 0
    if isinstance(names, (list, tuple)) and len(names) == n:
        return [str(x) if x is not None else "" for x in names]
    return [""] * n


def _axis(group, axis: str, path) -> tuple[list, list]:
    """(labels as tuples of str/int, level names) of a fixed-format axis."""
    import h5py  # deferred: +0.1 s, and the parse runs in a guarded child (pop3d.guard)

    variety = _text(group.attrs.get(f"{axis}_variety", b"regular"), path, f"{axis}_variety")
    if variety == "regular":
        ds = group.get(axis)
        if not isinstance(ds, h5py.Dataset) or ds.ndim != 1:
            raise FormatError(path, f"{axis} is missing", column=axis)
        return [(v,) for v in _index_values(ds[()], path, axis)], [""]
    if variety != "multi":
        raise FormatError(path, f"axis layout {variety!r} is not read", column=axis)
    n = int(np.asarray(group.attrs.get(f"{axis}_nlevels", 0)))
    if not 0 < n <= 16:
        raise FormatError(path, f"{axis}_nlevels is {n}", column=axis)
    levels, names = [], []
    for i in range(n):
        lev, lab = group.get(f"{axis}_level{i}"), group.get(f"{axis}_label{i}")
        if not isinstance(lev, h5py.Dataset) or not isinstance(lab, h5py.Dataset) or lab.dtype.kind not in "iu":
            raise FormatError(path, f"{axis} level {i} is missing or not an array", column=axis)
        values = _index_values(lev[()], path, f"{axis}_level{i}")
        codes = lab[()].astype(np.int64)
        if codes.size and (codes.max() >= len(values) or codes.min() < -1):
            raise FormatError(path, f"{axis} level {i} codes point outside its {len(values)} values",
                              column=f"{axis}_label{i}")
        levels.append([values[c] if c >= 0 else "" for c in codes])
        name = lev.attrs.get("name", b"N.")
        names.append("" if bytes(name) == b"N." else _text(name, path, f"{axis}_level{i}.name"))
    if len({len(v) for v in levels}) != 1:
        raise FormatError(path, f"{axis} levels have different lengths", column=axis)
    return [tuple(t) for t in zip(*levels)], names


def _fixed_layout(group, path) -> dict:
    import h5py  # deferred: +0.1 s, and the parse runs in a guarded child (pop3d.guard)

    columns, level_names = _axis(group, "axis0", path)
    index, _ = _axis(group, "axis1", path)
    nblocks = int(np.asarray(group.attrs.get("nblocks", 0)))
    if not 0 <= nblocks <= 64:
        raise FormatError(path, f"nblocks is {nblocks}", column="nblocks")
    pos = {c: i for i, c in enumerate(columns)}
    values = np.full((len(index), len(columns)), np.nan)
    for b in range(nblocks):
        ds = group.get(f"block{b}_values")
        if not isinstance(ds, h5py.Dataset):
            raise FormatError(path, f"block{b}_values is missing or holds pickled objects (refused)",
                              column=f"block{b}_values")
        block = _numeric(ds, path, f"block{b}_values")
        if not bool(np.asarray(ds.attrs.get("transposed", 0))):
            block = block.T
        items, _ = _axis(group, f"block{b}_items", path)
        if block.shape != (len(index), len(items)) or any(t not in pos for t in items):
            raise FormatError(path, f"block{b} shape {block.shape} does not fit {len(index)} rows x "
                                    f"{len(items)} columns", column=f"block{b}_values")
        values[:, [pos[t] for t in items]] = block
    return {"values": values, "columns": [tuple(str(x) for x in c) for c in columns],
            "level_names": level_names, "index": _compact_index(index)}


def _compact_index(index: list):
    """One level of ints -> an (N,) int64 array (cheap to send from the child); else as is."""
    if index and all(len(r) == 1 and type(r[0]) is int for r in index):
        return np.array([r[0] for r in index], dtype=np.int64)
    return index


def read_pandas_table(path: str | Path, key: str | None = None) -> dict:
    """Read a pandas HDF5 frame (table or fixed format) with h5py.

    Parameters
    ----------
    path : str or Path
    key : str, optional
        Group to read; default ``df_with_missing``, else the only pandas group.

    Returns
    -------
    dict
        ``values`` (N, M) float64 (NaN = missing), ``columns`` list of M tuples
        of str (one per column level), ``level_names`` list of str,
        ``index`` list of N tuples (row labels: str or int, one per index level),
        or an (N,) int64 array when the rows are labelled by one integer level.
    """
    import h5py  # deferred: +0.1 s, and the parse runs in a guarded child (pop3d.guard)

    path = check_hdf5(path)
    try:
        with h5py.File(path, "r") as f:
            groups = [k for k, v in f.items() if isinstance(v, h5py.Group) and "pandas_type" in v.attrs]
            key = key or ("df_with_missing" if "df_with_missing" in groups else
                          (groups[0] if len(groups) == 1 else None))
            if key is None or key not in f:
                raise FormatError(path, "no pandas table in this HDF5 file" if not groups else
                                  f"several tables ({', '.join(groups)}); none is 'df_with_missing'")
            group = f[key]
            kind = _text(group.attrs.get("pandas_type", b""), path, "pandas_type")
            if kind == "frame_table" and "table" in group:
                return _table_layout(f, group, path)
            if kind == "frame":
                return _fixed_layout(group, path)
            raise FormatError(path, f"pandas layout {kind!r} is not read (want a DataFrame)", column=key)
    except (OSError, KeyError, ValueError, TypeError, IndexError, AttributeError) as exc:
        if isinstance(exc, FormatError):
            raise
        raise FormatError(path, f"cannot read this HDF5 file ({type(exc).__name__}: {exc})") from None


def _dims(ds, path, field: str):
    """The ``dims`` attribute (a JSON list of names) of a SLEAP dataset, or None."""
    if "dims" not in ds.attrs:
        return None
    raw = ds.attrs["dims"]
    try:
        dims = json.loads(_text(raw, path, f"{field}.dims")) if not isinstance(raw, np.ndarray) \
            else [_text(v, path, f"{field}.dims") for v in raw]
    except json.JSONDecodeError:
        raise FormatError(path, "the 'dims' attribute is not a JSON list", column=field) from None
    if not isinstance(dims, list) or not all(isinstance(d, str) for d in dims):
        raise FormatError(path, "the 'dims' attribute is not a list of names", column=field)
    return dims


def read_sleap_analysis(path: str | Path) -> dict:
    """Read a SLEAP analysis H5 with h5py (any axis order: ``dims`` attributes or legacy shapes).

    Returns
    -------
    dict
        ``tracks`` (I, 2, J, F) float64 px (tracks, xy, nodes, frames), ``scores``
        (I, J, F) float64 or None, ``nodes`` (J) str, ``names`` (I) str.
    """
    import h5py  # deferred: +0.1 s, and the parse runs in a guarded child (pop3d.guard)

    path = check_hdf5(path)
    try:
        with h5py.File(path, "r") as f:
            if "tracks" not in f or "node_names" not in f:
                raise FormatError(path, "not a SLEAP analysis file (no 'tracks'/'node_names')")
            tracks = _numeric(f["tracks"], path, "tracks")
            nodes = [_text(v, path, "node_names") for v in np.atleast_1d(f["node_names"][()])]
            names = [_text(v, path, "track_names") for v in np.atleast_1d(f["track_names"][()])] \
                if "track_names" in f else []
            scores = _numeric(f["point_scores"], path, "point_scores") if "point_scores" in f else None
            dims = _dims(f["tracks"], path, "tracks")
            sdims = _dims(f["point_scores"], path, "point_scores") if scores is not None else None
            flag = f.attrs.get("transpose")
            legacy_plain = (not bool(np.asarray(flag))) if flag is not None else \
                (tracks.ndim == 4 and tracks.shape[1] == len(nodes) and tracks.shape[2] == 2)
    except (OSError, KeyError, ValueError, TypeError, IndexError) as exc:
        if isinstance(exc, FormatError):
            raise
        raise FormatError(path, f"cannot read this HDF5 file ({type(exc).__name__}: {exc})") from None
    if dims is None:  # files from SLEAP itself: transpose=True (default) or False (else by shape)
        dims = ["frame", "node", "xy", "track"] if legacy_plain else ["track", "xy", "node", "frame"]
        sdims = ["frame", "node", "track"] if legacy_plain else ["track", "node", "frame"]
    tracks = _reorder(tracks, dims, ("track", "xy", "node", "frame"), path, "tracks")
    if tracks.shape[1] != 2 or tracks.shape[2] != len(nodes):
        raise FormatError(path, f"'tracks' shape {tracks.shape} (tracks, xy, nodes, frames) does not "
                                f"fit {len(nodes)} nodes", column="tracks")
    if scores is not None:
        scores = _reorder(scores, sdims or ["track", "node", "frame"], ("track", "node", "frame"),
                          path, "point_scores")
        want = (tracks.shape[0], tracks.shape[2], tracks.shape[3])
        if scores.shape != want:
            raise FormatError(path, f"'point_scores' shape {scores.shape} does not fit 'tracks' "
                                    f"{want}", column="point_scores")
    return {"tracks": tracks, "scores": scores, "nodes": nodes, "names": names}


def _reorder(arr: np.ndarray, dims, want, path, field: str) -> np.ndarray:
    if arr.ndim != len(want) or sorted(dims) != sorted(want):
        raise FormatError(path, f"{field} has shape {arr.shape} and dims {dims}; expected the "
                                f"dimensions {', '.join(want)}", column=field)
    return arr.transpose([dims.index(d) for d in want])
