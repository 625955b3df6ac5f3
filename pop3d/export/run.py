"""One export, start to finish: select, name, extract images, write labels, manifest.

Order matters for resumability: the manifest of a previous run (and the
annotation files it lists) are removed first, images are extracted (skipping
those already done), then the annotation files are written, and the manifest
last. An interrupted export therefore never has a manifest, and rerunning the
same command continues where it stopped.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from ..errors import EmptyResultError, Pop3dError
from ..names import check_name, inside_root
from .coco import coco_image_name, coco_names, write_coco
from .dlc import dlc_image_name, write_dlc
from .images import ImageSettings, extract_images, prune_images
from .lift3d import write_lift3d
from .manifest import MANIFEST, build_manifest, write_manifest
from .records import CropSettings, build_table, check_file_names, write_image_index
from .resolution import match_video_sizes
from .select import SelectOptions, select
from .threedpop import n6000_image_name, n6000_mixed_records, write_3dpop, write_n6000
from .yolo import write_yolo, yolo_image_name

__all__ = ["FORMATS", "ExportOptions", "run_export"]

FORMATS = ("coco", "dlc", "yolo", "yolo-pose", "3dpop", "n6000", "lift3d")
_NAMERS = {"coco": coco_image_name, "dlc": dlc_image_name, "yolo": yolo_image_name,
           "yolo-pose": yolo_image_name, "n6000": n6000_image_name}
_NO_IMAGES = ("3dpop", "lift3d")
_STREAMED = ("coco", "yolo", "yolo-pose")      # image names of coco_names, labels from the RecordTable


@dataclass
class ExportOptions:
    """What to export and how.

    Attributes
    ----------
    format : str, one of FORMATS.
    out : Path, export folder.
    select : SelectOptions
    crop : CropSettings (used when ``select.crop``).
    images : ImageSettings or None (None: labels only, no image files).
    scorer : str, DeepLabCut scorer name.
    hash_videos : bool, hash the videos in the manifest.
    rescale : bool
        When a video's size differs from its calibration's, scale the keypoints and
        cameras to the video (said in the summary) instead of refusing.
    n6000_nulls : bool
        N6000: write missing keypoints as ``null`` (the official ``ImageReader``
        cannot draw those); by default they are left out of the JSON.
    """

    format: str
    out: Path
    select: SelectOptions = field(default_factory=SelectOptions)
    crop: CropSettings = field(default_factory=CropSettings)
    images: ImageSettings | None = field(default_factory=ImageSettings)
    scorer: str = "pop3d"
    hash_videos: bool = True
    rescale: bool = False
    n6000_nulls: bool = False


def _check(opt: ExportOptions) -> ExportOptions:
    if opt.format not in FORMATS:
        raise Pop3dError(f"unknown export format {opt.format!r}; choose from {', '.join(FORMATS)}")
    if opt.format == "n6000" and opt.select.crop:
        raise Pop3dError("the n6000 format holds full frames; drop --crop")
    if opt.format == "n6000":
        opt = replace(opt, select=replace(opt.select, whole_frames=True))
    if opt.format in _NO_IMAGES:
        opt = replace(opt, images=None)
    return opt


def run_export(sources, options: ExportOptions, dry_run: bool = False, progress: bool = True,
               on_image=None, units: dict | None = None) -> dict:
    """Export some sequences.

    Parameters
    ----------
    sources : list of ExportSource
    options : ExportOptions
    dry_run : bool
        Only select and count (nothing is written).
    progress : bool
        Show a tqdm bar on stderr while extracting images.
    on_image : callable(record), optional
        Called after every image (tests interrupt the export with it).
    units : dict, optional
        ``sources`` is one shard of a larger export: the sequence names and bird IDs of
        the whole export, over which the splits are assigned (see
        :func:`pop3d.export.select.select` and :mod:`pop3d.export.shards`).

    Returns
    -------
    dict: ``counts`` per split, ``excluded``, ``explain`` (why: see
    :mod:`pop3d.export.explain`; ``explain["empty"]`` is the reason of an empty
    dry run), ``rescaled``, ``leakage``, ``images``, ``outputs``, ``out``.

    Raises
    ------
    EmptyResultError
        (exit 4) Not a dry run and no image or no bird instance would be exported.
    """
    opt = _check(options)
    namer = _NAMERS.get(opt.format)
    _check_names(sources)
    sources, rescaled = match_video_sizes(sources, opt.rescale) \
        if opt.images is not None and namer else (list(sources), [])
    sel = select(sources, opt.select, units)
    summary = {"format": opt.format, "out": str(opt.out), "counts": sel.counts(),
               "excluded": sel.excluded, "explain": sel.explain, "rescaled": rescaled,
               "leakage": sel.leakage, "dry_run": dry_run}
    if dry_run:
        return summary
    if sel.explain["empty"]:
        err = EmptyResultError(f"nothing to export: {sel.explain['empty']}")
        err.summary = summary                   # the CLI still prints it with --json
        raise err
    out = Path(opt.out)
    out.mkdir(parents=True, exist_ok=True)
    ext = (opt.images.format if opt.images else "") or ("png" if opt.format == "dlc" else "jpg")
    if namer is None:    # 3dpop, lift3d: written from the selection (no image table: ~0.7 GB at 36k x 10 birds)
        _forget_previous(out)
        prune_images(out, [])
        return _finish(opt, sel, out, _write_labels(opt, sel, [], {}, sel.sources, out), ext, rescaled,
                       None, summary)
    table = build_table(sel, opt.crop)
    streamed = opt.format in _STREAMED         # written from the arrays: no object per bird instance
    records = None if streamed else table.records()
    if streamed:
        table.file_names = coco_names(table, ext)
        check_file_names(out, table)
    else:
        for r in records:
            r.file_name = _safe_name(out, r, namer(r, ext))
    _forget_previous(out)
    mixed = n6000_mixed_records(records, opt.select.seed, ext) if opt.format == "n6000" else {}
    img_counts = None
    names = (table.file_names if streamed else [r.file_name for r in records]) + \
        [r.file_name for r in mixed.values()]
    pruned = prune_images(out, names)
    if opt.images is not None:
        settings = replace(opt.images, format=ext)
        if streamed:
            records = table.records()
        img_counts = _images(records + list(mixed.values()), sel.sources, out, settings, progress,
                             on_image)
        img_counts["pruned"] = pruned
    outputs = _write_labels(opt, sel, table if streamed else records, mixed, sel.sources, out)
    outputs.append(write_image_index(table if streamed else records + list(mixed.values()), out))
    return _finish(opt, sel, out, outputs, ext, rescaled, img_counts, summary)


def _finish(opt, sel, out, outputs: list, ext: str, rescaled, img_counts, summary: dict) -> dict:
    """Write the manifest (last: an interrupted export has none); the summary with the outputs."""
    params = {"crop": asdict(opt.crop), "images": asdict(opt.images) if opt.images else None,
              "image_ext": ext, "scorer": opt.scorer, "rescaled": rescaled,
              "n6000_nulls": opt.n6000_nulls}
    man = build_manifest(sel, opt.format, out, outputs, params, img_counts, opt.hash_videos)
    outputs.append(write_manifest(man, out))
    summary.update(images=img_counts, outputs=[str(p) for p in outputs])
    return summary


def _images(records, sources, out, settings, progress, on_image):
    bar = None
    if progress:
        from ..progress import progress_bar as tqdm  # only on a terminal
        bar = tqdm(total=len(records), unit="img", desc="export images")
    try:
        return extract_images(records, sources, out, settings, bar, on_image)
    finally:
        if bar is not None:
            bar.close()


def _write_labels(opt, sel, records, mixed, sources, out) -> list:
    species = sources[0].species
    fmt = opt.format
    if fmt == "coco":
        return write_coco(records, species, out, sel.splits)
    if fmt in ("yolo", "yolo-pose"):
        return write_yolo(records, species, out, sel.splits, pose=fmt == "yolo-pose")
    if fmt == "dlc":
        return write_dlc(records, sources, species, out, sel.splits, opt.scorer)
    if fmt == "n6000":
        return write_n6000(records, mixed, sources, species, out, sel.splits,
                           nulls=opt.n6000_nulls)
    if fmt == "3dpop":
        return write_3dpop(sel, out)
    return write_lift3d(sel, out)


def _check_names(sources) -> None:
    """Sequence, camera and bird names become file and folder names: refuse unsafe ones."""
    for src in sources:
        check_name(src.name, "sequence", src.path)
        for cam in src.camera_names:
            check_name(cam, "camera", src.path)
        for bird in src.birds:
            check_name(bird, "bird", src.path)


def _safe_name(out: Path, rec, rel: str) -> str:
    """``rel`` after checking the names it is made of and that it stays inside ``out``."""
    check_name(rec.sequence, "sequence")
    check_name(rec.camera, "camera")
    for inst in rec.instances:
        check_name(inst.bird, "bird")
    inside_root(out, rel)
    return rel


def _forget_previous(out: Path) -> None:
    """Remove a previous manifest and the annotation files it lists (not the images)."""
    man = out / MANIFEST
    if not man.exists():
        return
    with contextlib.suppress(ValueError, OSError, TypeError, KeyError, AttributeError):
        for rec in json.loads(man.read_text(encoding="utf-8")).get("outputs", []):
            try:
                p = inside_root(out, rec["path"])     # never delete outside the export
            except Pop3dError:
                continue
            if p.is_file():
                p.unlink()
    man.unlink()
