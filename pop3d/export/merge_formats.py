"""Merging the per-sequence shards of a batch export, for DeepLabCut, N6000, lift3d and 3dpop.

Each merger gives the files ``pop3d export ROOT --format F`` writes, from the shards in
``<out>/.shards/<trial>/`` (finished, in dataset order); :mod:`pop3d.export.shards` calls
them and links the images listed in the shards' ``images.csv``. No merger reads a video
or a sequence: they read the shards' label files only.

- ``dlc``: the ``labeled-data/<sequence>-<camera>/`` tables are linked when the shard's
  individuals are the whole export's, else rebuilt with the export's individuals (slots
  ``bird1..birdN`` when the sequences have different birds; the shard's own H5 read with
  h5py); ``config.yaml`` (video sets of every shard) and ``splits.json`` written anew.
- ``n6000``: ``Annotation/<Split>-3D.json`` / ``-2D.json`` concatenated in sequence order with
  ``Image-ID`` renumbered (streamed, one shard in memory); ``Calibration/`` pickles linked.
- ``lift3d``: the per-sequence npz files linked, ``lift3d/index.json`` concatenated.
- ``3dpop``: each shard's ``PigeonNN/<trial>/`` tree linked (the ``Videos/`` symlinks
  recreated), the rows of ``Pop3DMetadata.csv`` merged as ``write_sequence`` merges them.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import numpy as np
import yaml

from ..atomic import write_text
from ..errors import Pop3dError
from ..names import inside_root

__all__ = ["link_file", "link_tree", "MERGERS"]


def link_file(src: Path, dst: Path) -> None:
    """Hard-link ``src`` to ``dst`` (replacing it), a copy where links are impossible; a symlink
    is recreated as a symlink to the same target."""
    if dst.exists() and not src.is_symlink() and os.path.samefile(src, dst):
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.link")
    tmp.unlink(missing_ok=True)
    if src.is_symlink():
        os.symlink(os.readlink(src), tmp)
    else:
        try:
            os.link(src, tmp)
        except OSError as exc:
            if exc.errno not in (errno.EXDEV, errno.EPERM, errno.EMLINK, errno.ENOTSUP):
                raise
            shutil.copy2(src, tmp)
    os.replace(tmp, dst)


def link_tree(src: Path, out: Path, rel: Path) -> list[Path]:
    """Link every file below ``src`` to ``out/rel/...`` (checked inside ``out``); the targets."""
    done = []
    for p in sorted(src.rglob("*")):
        if p.is_file() or p.is_symlink():
            dst = inside_root(out, str(rel / p.relative_to(src)))
            link_file(p, dst)
            done.append(dst)
    return done


def _json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise Pop3dError(f"{path}: unreadable shard file ({type(exc).__name__}: {exc}); rerun the batch "
                         "with --force") from None


def _yaml(path: Path) -> dict:
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise Pop3dError(f"{path}: unreadable shard file ({type(exc).__name__}); rerun the batch with --force") \
            from None


# ----- DeepLabCut ------------------------------------------------------------------------------
def merge_dlc(shards, out: Path, files, splits, manifests) -> list[Path]:
    """DeepLabCut project of the whole export (see the module docstring)."""
    from .dlc import dlc_config, dlc_individuals, dlc_splits_text

    cfgs = [_yaml(s / "config.yaml") for s in shards]
    scorer, multi = cfgs[0]["scorer"], any(c["multianimalproject"] for c in cfgs)
    birds = {m["sources"][0]["name"]: list(m["sources"][0]["birds"]) for m in manifests}
    individuals, identity, slots = dlc_individuals(birds) if multi else ([], False, {})
    written = []
    for shard, cfg, m in zip(shards, cfgs, manifests):
        seq = m["sources"][0]["name"]
        same = not multi or (cfg["multianimalproject"] and cfg["individuals"] == individuals)
        for csv in sorted(shard.glob(f"labeled-data/*/CollectedData_{scorer}.csv")):
            rel = csv.parent.relative_to(shard)
            if same:
                for p in (csv, csv.with_suffix(".h5")):
                    link_file(p, inside_root(out, str(rel / p.name)))
                    written.append(out / rel / p.name)
            else:
                written += _relabel_dlc(csv.with_suffix(".h5"), out, rel, scorer, individuals,
                                        slots[seq], birds[seq], cfg["multianimalproject"])
    parts = cfgs[0]["multianimalbodyparts"] if cfgs[0]["multianimalproject"] else cfgs[0]["bodyparts"]
    videos = {k: v for c in cfgs for k, v in c["video_sets"].items()}
    cfg = dlc_config(out, videos, parts, cfgs[0]["skeleton"], scorer, multi, individuals, identity)
    written.append(write_text(out / "config.yaml", yaml.safe_dump(cfg, sort_keys=False)))
    lists = [_json(s / "splits.json")["splits"] for s in shards]
    split_map = {s: [f for d in lists for f in d.get(s, ())] for s in splits}
    written.append(write_text(out / "splits.json", dlc_splits_text(split_map, slots)))
    return written


def _relabel_dlc(h5: Path, out: Path, rel: Path, scorer, individuals, slot: dict, birds, shard_multi) -> list[Path]:
    """One video's shard table with the export's individuals (columns moved, values unchanged)."""
    from .dlc import dlc_table, read_dlc_labels, write_dlc_tables

    df = read_dlc_labels(h5)
    parts = list(dict.fromkeys(df.columns.get_level_values("bodyparts")))
    data = np.full((len(df), len(individuals), len(parts), 2), np.nan)
    pos = {n: i for i, n in enumerate(individuals)}
    for c, col in enumerate(df.columns):
        d = dict(zip(df.columns.names, col))
        bird = d["individuals"] if shard_multi else birds[0]
        data[:, pos[slot[bird]], parts.index(d["bodyparts"]), "xy".index(d["coords"])] = df.iloc[:, c]
    table = dlc_table(data, df.index, scorer, parts, individuals=individuals)
    return write_dlc_tables(table, inside_root(out, str(rel / h5.stem)))


# ----- N6000 -----------------------------------------------------------------------------------
def merge_n6000(shards, out: Path, files, splits, manifests) -> list[Path]:
    """``Annotation/<Split>-3D.json`` / ``-2D.json`` concatenated, ``Image-ID`` renumbered.

    Streamed (the bytes of one ``json.dumps`` of the document): one shard's JSON in memory at a time.
    """
    from ..atomic import atomic_write

    written = []
    for s in splits:
        for kind in ("3D", "2D"):
            name = f"{s.capitalize()}-{kind}.json"
            paths = [p for p in (shard / "Annotation" / name for shard in shards) if p.is_file()]
            if not paths:
                continue
            sizes, info = [], None
            for p in paths:                              # first pass: the total the header states
                d = _json(p)
                info = info or d["info"]
                sizes.append(len(d["Annotations"]))
                del d
            with atomic_write(out / "Annotation" / name, "w") as fh:
                fh.write('{"info": ' + json.dumps({**info, "TotalImages": sum(sizes)}) + ', "Annotations": [')
                n = 0
                for p in paths:
                    for a in _json(p)["Annotations"]:
                        fh.write((", " if n else "") + json.dumps({**a, "Image-ID": n}))
                        n += 1
                fh.write("]}")
            written.append(out / "Annotation" / name)
    for shard in shards:
        if (shard / "Calibration").is_dir():
            link_tree(shard / "Calibration", out, Path("Calibration"))
    return written


# ----- lift3d ----------------------------------------------------------------------------------
def merge_lift3d(shards, out: Path, files, splits, manifests) -> list[Path]:
    """The shards' npz files linked, ``lift3d/index.json`` listing them in sequence order."""
    written, index = [], []
    for shard in shards:
        for entry in _json(shard / "lift3d" / "index.json"):
            dst = inside_root(out, entry["file"])
            link_file(inside_root(shard, entry["file"]), dst)
            written.append(dst)
            index.append(entry)
    written.append(write_text(out / "lift3d" / "index.json", json.dumps(index, indent=1)))
    return written


# ----- 3dpop -----------------------------------------------------------------------------------
def merge_3dpop(shards, out: Path, files, splits, manifests) -> list[Path]:
    """Each shard's sequence folder linked; ``Pop3DMetadata.csv`` with every sequence's row."""
    from ..atomic import commit_set
    from ..io.metadata import METADATA_NAME, read_metadata, write_metadata

    meta = out / METADATA_NAME
    rows = read_metadata(meta) if meta.exists() else []
    written = []
    for shard in shards:
        for seq_dir in sorted(p for p in shard.glob("Pigeon*/*") if p.is_dir()):
            rel = seq_dir.relative_to(shard)
            linked = link_tree(seq_dir, out, rel)
            written += [p for p in linked if p.name == "species.toml"]
        new = read_metadata(shard / METADATA_NAME)
        seen = {r["Sequence"] for r in new}
        rows = [r for r in rows if r["Sequence"] not in seen] + new
    rows.sort(key=lambda r: int(r["Sequence"]))
    with commit_set(out) as fs:
        write_metadata(meta, rows, fs)
    return written


#: Format -> merger(shards, out, image files, splits, shard manifests) -> files written.
MERGERS = {"dlc": merge_dlc, "n6000": merge_n6000, "lift3d": merge_lift3d, "3dpop": merge_3dpop}
