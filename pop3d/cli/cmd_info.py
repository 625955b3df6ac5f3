"""``pop3d info PATH``: summary of a dataset root, a sequence or an N6000 JSON."""

from __future__ import annotations

from pathlib import Path

from . import print_json

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("info", help="summarise a dataset root, a sequence or an N6000 JSON",
                       description="Print birds, frames per camera, calibration, missing data "
                                   "and any problem found.")
    p.add_argument("path", type=Path, help="dataset root, sequence folder, or N6000 .json")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def run(args) -> int:
    path: Path = args.path
    if path.suffix.lower() == ".json":
        return _info_n6000(path, args.json)
    from ..io.dataset import read_sequence
    from ..io.metadata import METADATA_NAME, find_sequences

    if (path / METADATA_NAME).exists() and not (path / "CalibrationInfo").is_dir():
        seqs = find_sequences(path)
        summaries = []
        for s in seqs:
            if not s.exists():
                summaries.append({"name": s.name, "path": str(s), "problems": ["folder missing"]})
                continue
            summaries.append(_sequence_summary(read_sequence(s)))
        if args.json:
            print_json({"root": str(path), "sequences": summaries})
        else:
            print(f"dataset root {path}: {len(seqs)} sequence(s)")
            for s in summaries:
                _print_summary(s)
        return 0
    summary = _sequence_summary(read_sequence(path))
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    return 0


def _sequence_summary(seq) -> dict:
    from ..checks import check_sequence

    s = seq.summary()
    s["problems"] = list(seq.problems) + check_sequence(seq)
    return s


def _print_summary(s: dict) -> None:
    print(f"\n{s['name']}  ({s['path']})")
    if "birds" not in s:
        print("  problems: " + "; ".join(s["problems"]))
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
    from ..io.n6000 import read_n6000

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
