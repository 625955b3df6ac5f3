"""Train/val/test splits and the leakage check.

Splits are made over *units* that are shuffled with the export seed and cut by
the split fractions:

- ``sequence``: whole sequences;
- ``bird``: bird IDs (a crop goes to its bird's split; a full frame showing
  birds of different splits is dropped and counted as ``mixed_split``);
- ``frame``: blocks of ``split_block`` consecutive frames of each sequence
  (adjacent frames are near-duplicates, so single frames would leak).

The leakage check lists, for every pair of splits, the sequences, bird IDs,
individuals (the ring number before the first ``_`` of a 3D-POP bird ID:
``452_0107`` and ``452_0407`` are the same pigeon on two days) and original
recordings (metadata ``ViconTrial``) that both contain.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from .sampling import sequence_rng

__all__ = ["assign_splits", "leakage_report", "split_units"]


def split_units(units, fractions: dict, seed: int, salt: str = "") -> dict:
    """Assign units to splits by shuffled cumulative fractions.

    Parameters
    ----------
    units : list of hashable, sorted deterministically by the caller.
    fractions : dict of split name -> share (normalised here).
    seed : int
    salt : str, mixed into the seed (e.g. a sequence name).

    Returns
    -------
    dict unit -> split name. With at least as many units as splits, every split
    with a positive share gets at least one unit.
    """
    units = list(units)
    names = [n for n, f in fractions.items() if f > 0]
    share = np.array([fractions[n] for n in names], dtype=np.float64)
    share /= share.sum()
    n = len(units)
    counts = np.floor(share * n).astype(int)
    for i in np.argsort(-(share * n - counts))[: n - counts.sum()]:
        counts[i] += 1
    if n >= len(names):
        for i in np.flatnonzero(counts == 0):
            counts[i] += 1
            counts[np.argmax(counts)] -= 1
    order = sequence_rng(seed, "split:" + salt).permutation(n)
    out, start = {}, 0
    for name, cnt in zip(names, counts):
        for j in order[start:start + cnt]:
            out[units[j]] = name
        start += cnt
    return out


def assign_splits(sources, images, instances, opt) -> np.ndarray:
    """Split name of every image.

    Parameters
    ----------
    sources : list of ExportSource
    images, instances : dict of arrays (see :class:`pop3d.export.select.Selection`).
    opt : SelectOptions

    Returns
    -------
    (N,) str (object) array; ``""`` = birds of several splits in one full frame.
    """
    n = images["source"].size
    if not opt.split_by:
        return np.full(n, "all", dtype=object)
    fr, seed = opt.split_fractions, opt.seed
    if opt.split_by == "sequence":
        m = split_units(sorted({s.name for s in sources}), fr, seed)
        return np.array([m[sources[i].name] for i in images["source"]], dtype=object)
    if opt.split_by == "frame":
        out = np.empty(n, dtype=object)
        for si, src in enumerate(sources):
            sel = images["source"] == si
            block = src.frames[images["row"][sel]] // max(int(opt.split_block), 1)
            m = split_units(sorted(set(block.tolist())), fr, seed, src.name)
            out[sel] = [m[b] for b in block.tolist()]
        return out
    if opt.split_by == "bird":
        return _bird_splits(sources, images, instances, fr, seed)
    raise ValueError(f"unknown split_by {opt.split_by!r}")


def _bird_splits(sources, images, instances, fractions, seed) -> np.ndarray:
    """Split by bird ID; full frames with birds of several splits get ``""``."""
    ids = sorted({b for s in sources for b in s.birds})
    m = split_units(ids, fractions, seed)
    inst_split = np.array([m[sources[images["source"][i]].birds[b]]
                           for i, b in zip(instances["image"], instances["bird"])], dtype=object)
    out = np.full(images["source"].size, "", dtype=object)
    first = {}
    for i, s in zip(instances["image"].tolist(), inst_split.tolist()):
        if i not in first:
            first[i] = s
        elif first[i] != s:
            first[i] = ""
    for i, s in first.items():
        out[i] = s
    return out


def _individual(bird_id: str) -> str:
    """Physical individual of a bird ID (3D-POP: ring number before the day suffix)."""
    head, sep, tail = bird_id.partition("_")
    return head if sep and tail.isdigit() and len(tail) == 4 else bird_id


def leakage_report(sources, images, instances) -> dict:
    """What several splits share.

    Returns
    -------
    dict with keys ``sequences``, ``birds``, ``individuals``, ``recordings``, each a
    dict ``"a|b" -> sorted list`` for every pair of splits sharing something, and
    ``leaks`` (bool): True if any pair shares a sequence, bird or individual.
    """
    per: dict[str, dict[str, set]] = {}
    for i, b in zip(instances["image"].tolist(), instances["bird"].tolist()):
        split = images["split"][i]
        src = sources[images["source"][i]]
        d = per.setdefault(split, {"sequences": set(), "birds": set(), "individuals": set(),
                                   "recordings": set()})
        d["sequences"].add(src.name)
        d["birds"].add(src.birds[b])
        d["individuals"].add(_individual(src.birds[b]))
        if src.recording:
            d["recordings"].add(src.recording)
    report = {k: {} for k in ("sequences", "birds", "individuals", "recordings")}
    for a, b in combinations(sorted(per), 2):
        for key in report:
            shared = sorted(per[a][key] & per[b][key])
            if shared:
                report[key][f"{a}|{b}"] = shared
    report["leaks"] = any(report[k] for k in ("sequences", "birds", "individuals"))
    return report
