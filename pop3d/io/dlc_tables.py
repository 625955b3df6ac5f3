"""DeepLabCut's tables: the one DeepLabCut writer of pop3d.

:func:`dlc_table` builds DeepLabCut's DataFrame (columns ``(scorer, [individuals,]
bodyparts, coords)``), :func:`write_dlc_tables` writes it as ``.h5`` (key
``df_with_missing``) and/or ``.csv``, and :func:`write_dlc_predictions` writes one video's
predictions as DeepLabCut's ``analyze_videos`` does. The labelled-data export
(:mod:`pop3d.export.dlc`) and the simulated detector (:mod:`pop3d.synth.detector`) both
write through them; pop3d reads these files back with h5py only
(:func:`pop3d.qa.predictions.read_prediction_file`).

Coordinates are px with OpenCV pixel centres; NaN = missing (empty CSV fields).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..atomic import atomic_write

__all__ = ["dlc_table", "write_dlc_tables", "write_dlc_predictions"]


def dlc_table(values, index, scorer: str, bodyparts, coords=("x", "y"),
              individuals=None) -> pd.DataFrame:
    """DeepLabCut's DataFrame.

    Parameters
    ----------
    values : (N, I, K, len(coords)) float64 (px; likelihood in [0, 1]), NaN = missing;
        (N, K, len(coords)) when ``individuals`` is None
    index : pandas Index or list of row labels (ints, or tuples such as
        ``("labeled-data", video, image)`` for a MultiIndex)
    scorer : str
    bodyparts : (K,) str
    coords : names of the last column level
    individuals : (I,) str, or None for a single-animal table
    """
    values = np.asarray(values, dtype=np.float64)
    if individuals is None:
        cols = pd.MultiIndex.from_product([[scorer], list(bodyparts), list(coords)],
                                          names=["scorer", "bodyparts", "coords"])
    else:
        cols = pd.MultiIndex.from_product([[scorer], list(individuals), list(bodyparts), list(coords)],
                                          names=["scorer", "individuals", "bodyparts", "coords"])
    if not isinstance(index, pd.Index):
        index = pd.MultiIndex.from_tuples(index) if index and isinstance(index[0], tuple) \
            else pd.Index(index)
    return pd.DataFrame(values.reshape(len(index), -1), index=index, columns=cols)


def write_dlc_tables(df: pd.DataFrame, stem, h5: bool = True, csv: bool = True,
                     h5_format: str = "fixed", float_format: str | None = None) -> list[Path]:
    """Write ``stem.h5`` (key ``df_with_missing``) and/or ``stem.csv`` atomically.

    ``h5_format`` "fixed" is what DeepLabCut's labelling tools write,
    "table" what ``analyze_videos`` writes. Empty CSV fields for NaN.
    """
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    if h5:
        path = stem.with_suffix(".h5")
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            df.to_hdf(tmp, key="df_with_missing", mode="w", format=h5_format)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        out.append(path)
    if csv:
        with atomic_write(stem.with_suffix(".csv"), "w") as fh:
            df.to_csv(fh, float_format=float_format)
        out.append(stem.with_suffix(".csv"))
    return out


def write_dlc_predictions(path: str | Path, xy, likelihood, individuals, bodyparts,
                          scorer: str = "DLC_pop3d") -> Path:
    """Write one video's predictions as DeepLabCut's ``analyze_videos`` does.

    Integer frame index 0..F-1, columns (scorer, individuals, bodyparts, coords)
    with ``x, y, likelihood``. ``.csv`` or ``.h5`` (table format) by suffix.

    Parameters
    ----------
    path : str or Path
    xy : (F, I, K, 2) float px, NaN = missing
    likelihood : (F, I, K) float
    individuals : (I,) str, bodyparts : (K,) str
    """
    path = Path(path)
    xy = np.asarray(xy, dtype=np.float64)
    F = xy.shape[0]
    values = np.concatenate([xy, np.asarray(likelihood, dtype=np.float64)[..., None]], axis=-1)
    df = dlc_table(values, pd.RangeIndex(F), scorer, bodyparts, ("x", "y", "likelihood"),
                   individuals=individuals)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".h5"):
        raise ValueError(f"{path}: DeepLabCut predictions are .csv or .h5")
    write_dlc_tables(df, path.with_suffix(""), h5=suffix == ".h5", csv=suffix == ".csv",
                     h5_format="table", float_format="%.4f")
    return path
