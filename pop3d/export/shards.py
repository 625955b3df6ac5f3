"""An export of a whole dataset root built as per-sequence shards, then merged (``pop3d batch --steps export``).

No task holds the whole dataset:

1. the split *units* of the root are listed first (:func:`export_units`: every sequence
   name and every bird ID of the metadata), so each shard assigns its images to the
   same splits as ``pop3d export ROOT`` does (leakage-safe: a sequence or bird is in one
   split whichever shard sees it);
2. each sequence is exported alone into ``<out>/.shards/<trial>/`` (:func:`export_shard`,
   the ordinary :func:`pop3d.export.run.run_export`, resumable image by image);
3. :func:`merge_shards` puts the shards together in ``<out>``: images are hard-linked
   (copied across file systems), COCO image and annotation ids renumbered in sequence
   order (the ids the export of the whole root gives), YOLO labels linked and
   ``data.yaml`` written for the splits present, the other formats by
   :mod:`pop3d.export.merge_formats` (DeepLabCut tables with the export's individuals,
   N6000 JSON renumbered, lift3d npz and 3dpop sequence folders linked),
   ``images.csv`` concatenated, and one manifest with the counts, exclusions and
   leakage report of the whole export. The split shares are checked on the merged result.

Every format of ``pop3d export`` (:data:`SHARD_FORMATS`); the merged files equal those of
``pop3d export ROOT`` (``tests/batch/test_batch_export.py``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path

import yaml

from ..atomic import write_text
from ..errors import Pop3dError
from ..names import check_name, inside_root
from .manifest import MANIFEST, file_hash, write_manifest
from .merge_formats import MERGERS, link_file

__all__ = ["SHARD_FORMATS", "SHARDS", "shard_folder", "shard_manifest", "export_units", "options_to_dict", "options_from_dict",
           "export_shard", "merge_shards"]

#: Formats a batch export can merge from shards (every format of ``pop3d export``).
SHARD_FORMATS = ("coco", "yolo", "yolo-pose", "dlc", "3dpop", "n6000", "lift3d")
#: Folder of the shards inside the export folder.
SHARDS = ".shards"


#: Subfolder of a 3dpop shard: a dataset root (the shard folder, named like a trial, would be
#: taken for the sequence folder itself by ``write_sequence``).
DATASET = "dataset"


def shard_folder(out, sequence: str) -> Path:
    """``<out>/.shards/<sequence>`` (the name checked)."""
    check_name(sequence, "sequence")
    return inside_root(Path(out), SHARDS, sequence)


def shard_manifest(out, sequence: str) -> Path | None:
    """The manifest of a finished shard (``<shard>/manifest.json``, 3dpop ``<shard>/dataset/...``), else None."""
    folder = shard_folder(out, sequence)
    return next((p for p in (folder / MANIFEST, folder / DATASET / MANIFEST) if p.is_file()), None)


def export_units(sequence_folders) -> dict:
    """The units of a root: ``{"sequences": [trial, ...], "birds": [bird ID, ...], "cameras": [...]}``.

    Bird IDs come from the metadata's ``Subjects`` (a shard whose sequence has other
    birds refuses a bird split, so it can never differ from the whole root's). The
    cameras and birds also let a shard accept ``--birds``/``--cameras`` names that only
    other sequences have.
    """
    from ..io.dataset import camera_names
    from ..io.metadata import metadata_row_for

    birds: set[str] = set()
    cams: set[str] = set()
    for seq in sequence_folders:
        row = metadata_row_for(seq)
        birds.update((row or {}).get("Subjects") or ())
        cams.update(camera_names(Path(seq), Path(seq).name))
    return {"sequences": sorted(Path(s).name for s in sequence_folders), "birds": sorted(birds),
            "cameras": sorted(cams)}


def options_to_dict(opt) -> dict:
    """ExportOptions -> plain JSON (a batch task carries it to a worker)."""
    d = asdict(opt)
    d["out"] = str(opt.out)
    return json.loads(json.dumps(d))


def options_from_dict(d: dict):
    """Plain JSON -> ExportOptions (inverse of :func:`options_to_dict`)."""
    from .images import ImageSettings
    from .records import CropSettings
    from .run import ExportOptions
    from .select import SelectOptions

    sel = dict(d["select"])
    for k in ("cameras", "birds", "frame_range"):
        if sel.get(k) is not None:
            sel[k] = tuple(sel[k])
    return ExportOptions(d["format"], Path(d["out"]), SelectOptions(**sel), CropSettings(**d["crop"]),
                         ImageSettings(**d["images"]) if d.get("images") else None, d.get("scorer", "pop3d"),
                         bool(d.get("hash_videos", True)), bool(d.get("rescale", False)),
                         bool(d.get("n6000_nulls", False)))


def check_shard_format(fmt: str) -> None:
    """Refuse a format the merge cannot build from shards."""
    if fmt not in SHARD_FORMATS:
        raise Pop3dError(f"batch export: format {fmt!r} is not merged from shards (choose from "
                         f"{', '.join(SHARD_FORMATS)})")


def export_shard(sequence_path, workspace, options, units: dict) -> dict:
    """Export one sequence into its shard folder; returns run_export's summary.

    Raises
    ------
    Pop3dError
        The sequence has a bird the root's metadata does not list (a bird split would differ).
    EmptyResultError
        Nothing of this sequence is exported (its shard manifest is removed first).
    """
    from .loading import load_sources
    from .run import run_export

    check_shard_format(options.format)
    src = load_sources(sequence_path, workspace=workspace, keep_sequence=options.format == "3dpop")
    name = src[0].name
    unknown = sorted(set(src[0].birds) - set(units.get("birds") or ()))
    if options.select.split_by == "bird" and unknown:
        raise Pop3dError(f"{sequence_path}: bird(s) {', '.join(unknown)} are not in the metadata's Subjects; "
                         "a bird split over shards needs every bird listed there")
    shard = shard_folder(options.out, name)
    (shard / MANIFEST).unlink(missing_ok=True)
    (shard / DATASET / MANIFEST).unlink(missing_ok=True)
    target = shard / DATASET if options.format == "3dpop" else shard
    return run_export(src, replace(options, out=target), progress=False, units=units)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise Pop3dError(f"{path}: unreadable shard file ({type(exc).__name__}: {exc}); rerun the batch "
                         "with --force") from None


def _image_rows(shard: Path) -> list[list[str]]:
    """Rows of a shard's ``images.csv`` (without the header)."""
    lines = (shard / "images.csv").read_text(encoding="utf-8").splitlines()
    return [ln.split(",") for ln in lines[1:] if ln.strip()]


def _merge_coco(shards: list[Path], out: Path, splits: list[str]) -> list[Path]:
    """COCO files of the shards, image ids offset by the images of earlier shards, annotation ids renumbered.

    Streamed: the file is written item by item with ``json.dumps``'s own separators (the same
    bytes as one ``json.dumps`` of the whole document), each shard's items read one at a time
    (:mod:`pop3d.export.jsonstream`; a 36,000-frame shard's annotations parsed whole are ~1.5 GB).
    """
    from ..atomic import atomic_write
    from .jsonstream import object_head

    offsets, total = [], 0
    for shard in shards:
        offsets.append(total)
        total += len(_image_rows(shard))
    written = []
    for name in ["annotations.json"] + ([f"annotations_{s}.json" for s in splits] if splits != ["all"] else []):
        present = [(shard / name, off) for shard, off in zip(shards, offsets) if (shard / name).exists()]
        if not present:
            continue
        keys, first = object_head(present[0][0], ("images", "annotations"))
        with atomic_write(out / name, "w") as fh:
            fh.write("{")
            for i, key in enumerate(keys):
                fh.write(("" if i == 0 else ", ") + json.dumps(key) + ": ")
                if key in ("images", "annotations"):
                    _stream_items(fh, present, key)
                else:
                    fh.write(json.dumps(first[key]))
            fh.write("}")
        written.append(out / name)
    return written


def _stream_items(fh, present: list, key: str) -> None:
    """Write the JSON list ``key`` of every shard file, ids made those of the whole export."""
    from .jsonstream import list_items

    fh.write("[")
    n = 0
    for path, offset in present:
        for item in list_items(path, key):
            if key == "images":
                item = {**item, "id": item["id"] + offset}
            else:
                item = {**item, "id": n + 1, "image_id": item["image_id"] + offset}
            fh.write((", " if n else "") + json.dumps(item))
            n += 1
    fh.write("]")


def _merge_yolo(shards: list[Path], out: Path, files: list[str], splits: list[str]) -> list[Path]:
    """Link every label file; ``data.yaml`` for the splits of the whole export."""
    from .yolo import label_path

    wanted = {label_path(f) for f in files}
    for old in (out / "labels").rglob("*.txt") if (out / "labels").is_dir() else ():
        if str(old.relative_to(out)) not in wanted:
            old.unlink()
    for shard in shards:
        for f, *_ in _image_rows(shard):
            link_file(shard / label_path(f), inside_root(out, label_path(f)))
    shard = yaml.safe_load((shards[0] / "data.yaml").read_text(encoding="utf-8"))
    names = splits or ["all"]
    data = {"train": f"images/{'train' if 'train' in names else names[0]}",
            "val": f"images/{'val' if 'val' in names else names[0]}", "names": shard["names"]}
    if "test" in names:                                  # the key order of pop3d.export.yolo.write_yolo
        data["test"] = "images/test"
    data |= {k: v for k, v in shard.items() if k not in ("train", "val", "test", "names")}
    return [write_text(out / "data.yaml", yaml.safe_dump(data, sort_keys=False))]


def _counts(manifests: list[dict], members: dict, split_order: list[str]) -> dict:
    """Counts per split of the whole export (images, instances summed; sequences, birds as sets)."""
    out = {}
    for s in split_order:
        per = [m["counts"][s] for m in manifests if s in m["counts"]]
        if per:
            mem = members.get(s, {})
            out[s] = {"images": sum(p["images"] for p in per), "instances": sum(p["instances"] for p in per),
                      "sequences": len(mem.get("sequences", ())) or sum(p["sequences"] for p in per),
                      "birds": len(mem.get("birds", ()))}
    return out


def _members(manifests: list[dict]) -> dict:
    merged: dict[str, dict[str, set]] = {}
    for m in manifests:
        for s, d in (m.get("split_members") or {}).items():
            for k, v in d.items():
                merged.setdefault(s, {}).setdefault(k, set()).update(v)
    return {s: {k: sorted(v) for k, v in d.items()} for s, d in merged.items()}


def _check_shares(selection: dict, splits: list[str], units: dict) -> None:
    """The merged export must give every positive share a split (as ``pop3d export ROOT`` checks)."""
    if not selection.get("split_by"):
        return
    empty = [s for s, f in selection["split_fractions"].items() if f > 0 and s not in splits]
    if empty:
        shares = "/".join(f"{v:g}" for v in selection["split_fractions"].values())
        raise Pop3dError(f"--split {selection['split_by']}: the shares {shares} cannot be honoured: "
                         f"{len(units.get('sequences', ()))} sequence(s) leave split(s) {', '.join(empty)} "
                         "without images; give --fractions with fewer non-zero shares, or use --split frame")


def _prune(out: Path, keep: set[str]) -> int:
    """Delete the images a previous merge listed in ``images.csv`` that this one does not."""
    path = out / "images.csv"
    if not path.exists():
        return 0
    removed = 0
    for line in path.read_text(encoding="utf-8").splitlines()[1:]:
        f = line.split(",", 1)[0]
        if f and f not in keep:
            try:
                p = inside_root(out, f)
            except Pop3dError:
                continue
            if p.is_file():
                p.unlink()
                removed += 1
    return removed


def merge_shards(out, sequences: list[str], units: dict | None = None, command=None) -> dict:
    """Merge the finished shards of ``sequences`` (in dataset order) into one export in ``out``.

    Parameters
    ----------
    out : Path, the export folder (shards in ``<out>/.shards/<trial>``).
    sequences : list of str, the root's sequences in dataset order; those without a
        finished shard (nothing to export) are left out.
    units : dict, from :func:`export_units` (for the split-share message).
    command : list of str, optional, the batch command line (recorded in the manifest).

    Returns
    -------
    dict: ``counts``, ``shards`` (merged), ``images``, ``outputs`` and ``leakage``.

    Raises
    ------
    EmptyResultError
        No shard has anything to export.
    Pop3dError
        A split with a positive share is empty in the whole export.
    """
    from ..errors import EmptyResultError
    from .run import _forget_previous
    from .split import leakage_from_members

    out = Path(out)
    shards = [m.parent for s in sequences if (m := shard_manifest(out, s)) is not None]
    if not shards:
        raise EmptyResultError("nothing to export: no sequence of the root has an exported image or bird")
    manifests = [_read_json(s / MANIFEST) for s in shards]
    fmt = manifests[0]["format"]
    check_shard_format(fmt)
    order = list(manifests[0]["selection"]["split_fractions"]) if manifests[0]["selection"].get("split_by") \
        else ["all"]
    present = {s for m in manifests for s in m["counts"]}
    splits = [s for s in order if s in present]
    _check_shares(manifests[0]["selection"], splits, units or {})
    has_index = (shards[0] / "images.csv").is_file()          # not for 3dpop / lift3d (no images)
    rows = [r for s in shards for r in _image_rows(s)] if has_index else []
    if fmt == "n6000":                       # as run_export lists them: every view, then the mixed views
        rows = [r for r in rows if "/MixedViews/" not in r[0]] + [r for r in rows if "/MixedViews/" in r[0]]
    files = [r[0] for r in rows]
    pruned = _prune(out, set(files))          # before the old images.csv goes with the old manifest
    _forget_previous(out)
    with_images = manifests[0].get("images") is not None
    if with_images:
        for shard in shards:
            for f, *_ in _image_rows(shard):
                link_file(shard / f, inside_root(out, f))
    if fmt == "coco":
        outputs = _merge_coco(shards, out, splits)
    elif fmt in ("yolo", "yolo-pose"):
        outputs = _merge_yolo(shards, out, files, splits)
    else:
        outputs = MERGERS[fmt](shards, out, files, splits, manifests)
    if has_index:
        header = (shards[0] / "images.csv").read_text(encoding="utf-8").splitlines()[0]
        outputs.append(write_text(out / "images.csv", "\n".join([header] + [",".join(r) for r in rows]) + "\n"))
    members = _members(manifests)
    man = _merged_manifest(manifests, out, outputs, members, splits, pruned, command)
    outputs.append(write_manifest(man, out))
    return {"counts": man["counts"], "shards": len(shards), "images": man["images"],
            "outputs": [str(p) for p in outputs], "leakage": leakage_from_members(members)}


def _merged_manifest(manifests, out: Path, outputs, members, splits, pruned, command) -> dict:
    from .split import leakage_from_members

    first = manifests[0]
    inputs, seen = [], set()
    for m in manifests:
        for i in m["inputs"]:
            if i["path"] not in seen:
                seen.add(i["path"])
                inputs.append(i)
    excluded = {k: sum(m["excluded"].get(k, 0) for m in manifests) for k in first["excluded"]}
    images = None
    if first.get("images") is not None:
        images = {k: sum(int(m["images"].get(k) or 0) for m in manifests)
                  for k in first["images"] if isinstance(first["images"][k], (int, float))}
        images["pruned"] = pruned
    rel = [{**file_hash(p), "path": str(Path(p).relative_to(out))} for p in outputs]
    return {**first, "command": command or first["command"], "batch": {"shards": [m["sources"][0]["name"]
                                                                                  for m in manifests]},
            "sources": [s for m in manifests for s in m["sources"]], "inputs": inputs,
            "counts": _counts(manifests, members, splits), "excluded": excluded,
            "explain": {"empty": None, "sequences": {m["sources"][0]["name"]: m["explain"] for m in manifests}},
            "leakage": leakage_from_members(members), "split_members": members, "images": images,
            "outputs": rel}
