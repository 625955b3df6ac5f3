"""Train/val/test splits and the leakage check.

Splits are made over *units* that are shuffled with the export seed and cut by
the split fractions:

- ``sequence``: whole sequences;
- ``bird``: bird IDs (a crop goes to its bird's split; a full frame showing
  birds of different splits is dropped and counted as ``mixed_split``);
- ``frame``: blocks of ``split_block`` consecutive frames of each sequence
  (adjacent frames are near-duplicates, so single frames would leak). A
  sequence whose selected frames span fewer blocks than the shares need
  (``ceil(1 / smallest share)``: 10 for 0.6/0.3/0.1) is cut into that many
  smaller blocks instead, and a note says so (:func:`frame_blocks`).

The leakage check lists, for every pair of splits, the sequences, bird IDs,
individuals (the ring number before the first ``_`` of a 3D-POP bird ID:
``452_0107`` and ``452_0407`` are the same pigeon on two days) and original
recordings (metadata ``ViconTrial``) that both contain.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from .sampling import sequence_rng

__all__ = ["assign_splits", "leakage_report", "split_units", "frame_blocks", "blocks_needed",
           "split_members", "leakage_from_members"]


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


def blocks_needed(fractions: dict) -> int:
    """Blocks a sequence needs so that every positive share gets its part: ceil(1 / min share)."""
    share = np.array([f for f in fractions.values() if f > 0], dtype=np.float64)
    share /= share.sum()
    return int(np.ceil(1.0 / share.min() - 1e-9))


def frame_blocks(frames, block: int, fractions: dict, name: str = "", notes=None) -> np.ndarray:
    """Block number of every selected frame of one sequence.

    Parameters
    ----------
    frames : (N,) int, video frame numbers of the selected images.
    block : int, wanted frames per block (``--split-block``).
    fractions : dict, split shares.
    name : str, sequence name (for the note).
    notes : list, optional; a sentence is appended when the block size is adapted.

    Returns
    -------
    (N,) int64 block ids. Blocks of ``block`` frames from frame 0; when that gives
    fewer blocks than :func:`blocks_needed`, the span of the selected frames is cut
    into that many equal blocks (at least one frame each).
    """
    f = np.asarray(frames, dtype=np.int64)
    block = max(int(block), 1)
    ids = f // block
    need = blocks_needed(fractions)
    if f.size == 0 or np.unique(ids).size >= need:
        return ids
    span = int(f.max() - f.min() + 1)
    small = max(span // need, 1)
    ids = (f - f.min()) // small
    if notes is not None:
        shares = "/".join(f"{v:g}" for v in fractions.values())
        notes.append(f"{name}: --split-block {block} gives {np.unique(f // block).size} "
                     f"block(s), the shares {shares} need {need}; used blocks of {small} "
                     f"frames ({np.unique(ids).size} blocks)")
    return ids


def assign_splits(sources, images, instances, opt, notes=None, units: dict | None = None) -> np.ndarray:
    """Split name of every image.

    Parameters
    ----------
    sources : list of ExportSource
    images, instances : dict of arrays (see :class:`pop3d.export.select.Selection`).
    opt : SelectOptions
    notes : list, optional; sentences about adapted block sizes are appended.
    units : dict, optional
        The units of the whole export when ``sources`` is one shard of it
        (``{"sequences": [...], "birds": [...]}``, every name of the root): the splits
        are then assigned over those, exactly as an export of the whole root does.

    Returns
    -------
    (N,) str (object) array; ``""`` = birds of several splits in one full frame.
    """
    n = images["source"].size
    if not opt.split_by:
        return np.full(n, "all", dtype=object)
    fr, seed = opt.split_fractions, opt.seed
    if opt.split_by == "sequence":
        names = (units or {}).get("sequences") or {s.name for s in sources}
        m = split_units(sorted(set(names)), fr, seed)
        return np.array([m[sources[i].name] for i in images["source"]], dtype=object)
    if opt.split_by == "frame":
        out = np.empty(n, dtype=object)
        for si, src in enumerate(sources):
            sel = images["source"] == si
            if not sel.any():
                continue
            block = frame_blocks(src.frames[images["row"][sel]], opt.split_block, fr, src.name,
                                 notes)
            m = split_units(sorted(set(block.tolist())), fr, seed, src.name)
            out[sel] = [m[b] for b in block.tolist()]
        return out
    if opt.split_by == "bird":
        return _bird_splits(sources, images, instances, fr, seed, (units or {}).get("birds"))
    raise ValueError(f"unknown split_by {opt.split_by!r}")


def _bird_splits(sources, images, instances, fractions, seed, all_birds=None) -> np.ndarray:
    """Split by bird ID; full frames with birds of several splits get ``""``."""
    ids = sorted(set(all_birds or ()) | {b for s in sources for b in s.birds})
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


def split_members(sources, images, instances) -> dict:
    """Per split, the sequences, bird IDs, individuals and recordings its bird instances belong to.

    Returns
    -------
    dict split -> {"sequences", "birds", "individuals", "recordings"} -> sorted list (plain JSON,
    so that shards of one export can be merged: :func:`leakage_from_members`).
    """
    per: dict[str, dict[str, set]] = {}
    img = np.asarray(instances["image"], dtype=np.int64)
    names, code = np.unique(np.asarray(images["split"], dtype=str), return_inverse=True)
    src_of = np.asarray(images["source"], dtype=np.int64)
    bmax = max((len(s.birds) for s in sources), default=0) + 1
    key = (code.ravel()[img] * len(sources) + src_of[img]) * bmax + np.asarray(instances["bird"])
    uniq, first = np.unique(key, return_index=True)
    for k in uniq[np.argsort(first)].tolist():  # each (split, source, bird) once, in order
        split, rest = str(names[k // bmax // len(sources)]), k // bmax
        src, b = sources[rest % len(sources)], k % bmax
        d = per.setdefault(split, {"sequences": set(), "birds": set(), "individuals": set(),
                                   "recordings": set()})
        d["sequences"].add(src.name)
        d["birds"].add(src.birds[b])
        d["individuals"].add(_individual(src.birds[b]))
        if src.recording:
            d["recordings"].add(src.recording)
    return {s: {k: sorted(v) for k, v in d.items()} for s, d in per.items()}


def leakage_from_members(members: dict) -> dict:
    """The leakage report (see :func:`leakage_report`) of :func:`split_members`' result."""
    per = {s: {k: set(v) for k, v in d.items()} for s, d in members.items()}
    report = {k: {} for k in ("sequences", "birds", "individuals", "recordings")}
    for a, b in combinations(sorted(per), 2):
        for key in report:
            shared = sorted(per[a][key] & per[b][key])
            if shared:
                report[key][f"{a}|{b}"] = shared
    report["leaks"] = any(report[k] for k in ("sequences", "birds", "individuals"))
    return report


def leakage_report(sources, images, instances) -> dict:
    """What several splits share.

    Returns
    -------
    dict with keys ``sequences``, ``birds``, ``individuals``, ``recordings``, each a
    dict ``"a|b" -> sorted list`` for every pair of splits sharing something, and
    ``leaks`` (bool): True if any pair shares a sequence, bird or individual.
    """
    return leakage_from_members(split_members(sources, images, instances))
