"""``pop3d info PATH``: summary of a dataset root, a sequence or an N6000 JSON."""

from __future__ import annotations

from pathlib import Path

from ..checks import check_sequence, check_video, count_rows
from ..io.layout import sequence_files
from ..io.metadata import METADATA_NAME, find_sequences, metadata_row_for
from ..io.n6000 import read_n6000
from . import print_json

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("info", help="summarise a dataset root, a sequence or an N6000 JSON",
                       description="Print birds, frames per camera, calibration, missing data "
                                   "and any problem found.")
    p.add_argument("path", type=Path, help="dataset root, sequence folder, or N6000 .json")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--full", action="store_true",
                   help="for a dataset root, read every sequence's tables too (missing data, "
                        "consistency checks); slow on the whole published dataset")
    p.set_defaults(func=run)


def run(args) -> int:
    path: Path = args.path
    if path.suffix.lower() == ".json":
        return _info_n6000(path, args.json)
    from ..io.dataset import read_sequence  # pandas: deferred, +0.45 s on `pop3d --help`

    if (path / METADATA_NAME).exists() and not (path / "CalibrationInfo").is_dir():
        seqs = find_sequences(path)
        summaries = []
        for s in seqs:
            if not s.exists():
                summaries.append({"name": s.name, "path": str(s), "problems": ["folder missing"]})
            elif args.full:
                summaries.append(_sequence_summary(read_sequence(s)))
            else:
                summaries.append(_quick_summary(s))
        if args.json:
            print_json({"root": str(path), "sequences": summaries})
        else:
            print(f"dataset root {path}: {len(seqs)} sequence(s)"
                  + ("" if args.full else " (quick look; --full or `pop3d info SEQUENCE` reads the data)"))
            for row in summaries:
                _print_summary(row)
        return 0
    summary = _sequence_summary(read_sequence(path))
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    return 0


def _sequence_summary(seq) -> dict:
    s = seq.summary()
    s["problems"] = list(seq.problems) + check_sequence(seq)
    return s


def _quick_summary(seq_dir: Path) -> dict:
    """Metadata, cameras, calibration and frame counts of a sequence without parsing its tables."""
    from ..io.dataset import camera_names  # pandas: deferred, +0.45 s on `pop3d --help`

    meta = metadata_row_for(seq_dir) or {}
    problems, cams = [], []
    for cam in camera_names(seq_dir, seq_dir.name):
        f = sequence_files(seq_dir, seq_dir.name, cam)
        missing = [k for k in ("intrinsics", "extrinsics", "sync", "keypoint2d", "keypoint3d", "bbox")
                   if not f[k].exists()]
        if missing:
            problems.append(f"{cam}: missing {', '.join(missing)}")
        rows = count_rows(f["keypoint2d"]) if f["keypoint2d"].exists() else 0
        for key in ("keypoint3d", "bbox"):
            if f[key].exists() and (n := count_rows(f[key])) < rows:
                problems.append(f"{f[key].name}: {n} rows, Keypoint2D has {rows}")
        if f["video"].exists():
            problem, _, _ = check_video(f["video"])
            if problem:
                problems.append(problem)
        cams.append({"name": cam, "frames": rows, "video": f["video"].exists()})
    if len({c["frames"] for c in cams}) > 1:
        problems.append("cameras have different frame counts")
    return {"name": seq_dir.name, "path": str(seq_dir), "birds": list(meta.get("Subjects", [])),
            "cameras": cams, "problems": problems, "quick": True}


def _print_summary(s: dict) -> None:
    print(f"\n{s['name']}  ({s['path']})")
    if "birds" not in s:
        print("  problems: " + "; ".join(s["problems"]))
        return
    if s.get("quick"):
        cams = ", ".join(f"{c['name']} {c['frames']} frames{'' if c['video'] else ' (no video)'}"
                         for c in s["cameras"])
        print(f"  {len(s['birds'])} bird(s): {', '.join(s['birds'])}; {cams}")
        for p in s["problems"]:
            print(f"   - {p}")
        return
    print(f"  species {s['species']}, {len(s['birds'])} bird(s): {', '.join(s['birds'])}")
    print(f"  {s['frames']} video frames, {s['points_per_bird']} points per bird")
    for c in s["cameras"]:
        print(f"  {c['name']}: {c['size'][0]}x{c['size'][1]} px, {c['frames']} frames, "
              f"fx {c['fx']:.1f} fy {c['fy']:.1f}, centre {c['center_mm']} mm, "
              f"{c['sync_flashes']} sync flashes")
    for b, m in s["missing_3d_fraction"].items():
        parts = ", ".join(f"{k} {100 * v:.1f}%" for k, v in m.items())
        print(f"  {b}: 3D missing {parts}")
    if s["problems"]:
        print("  problems:")
        for p in s["problems"]:
            print(f"   - {p}")
    else:
        print("  no problems found")


def _info_n6000(path: Path, as_json: bool) -> int:
    ds = read_n6000(path)
    birds = {b for im in ds.images for b in im.birds}
    cams = sorted({v["camera"] for im in ds.images for v in im.views if v["camera"]})
    s = {"path": str(path), "kind": ds.kind, "images": len(ds.images), "keypoints": ds.keypoints,
         "birds": sorted(birds), "cameras": cams, "info": ds.info}
    if as_json:
        print_json(s)
    else:
        print(f"{path}: N6000-style {ds.kind} JSON, {len(ds.images)} images, "
              f"{len(birds)} bird IDs, keypoints {', '.join(ds.keypoints)}")
    return 0
