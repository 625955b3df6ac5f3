"""``pop3d import-mocap`` and ``pop3d repair-swaps``: bring mo-cap data into a sequence."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pop3d.errors import Pop3dError

from ..mocap.assign import assign_markers, build_template_for, read_mapping, to_raw_tracking
from ..mocap.importers import read_mocap
from ..mocap.swaps import repair_swaps, write_swap_report
from ..names import check_name, inside_root
from ..species import default_species, read_species
from . import print_json

__all__ = ["register"]


def register(subparsers) -> None:
    """Add the ``import-mocap`` and ``repair-swaps`` sub-commands."""
    p = subparsers.add_parser(
        "import-mocap", help="read a Vicon CSV / C3D, assign markers to birds, write Raw3DTrackingData.csv + templates",
        description="Read FILE (Vicon Nexus CSV, C3D, or Raw3DTrackingData.csv), match its markers to birds and "
                    "rigid bodies by name (Subject:bp1, 452_0107_hd2 ...) or a --mapping CSV (label,bird,marker; "
                    "label,body,marker for a new species' labels, the bird from the label's subject; or "
                    "label,bird,body,marker), and write the dataset's Raw3DTrackingData.csv "
                    "(<bird>_<marker>_x/_y/_z) and, with --templates, a <bird>.mp marker template for every bird "
                    "that has none there, from the calmest stretch (all markers seen, least motion relative to "
                    "the body).")
    _common(p)
    p.add_argument("--out", type=Path, help="Raw3DTrackingData.csv to write")
    p.add_argument("--templates", type=Path, help="folder for <bird>.mp templates")
    p.add_argument("--calm-window", type=int, default=100, help="frames in the calm stretch (default 100)")
    p.add_argument("--rebuild-templates", action="store_true",
                   help="replace the .mp templates already in --templates (default: kept)")
    p.add_argument("--drop-unassigned", action="store_true",
                   help="leave out labels that are no bird's marker (default: kept as Subject_Marker, "
                        "so the LED sync object can be used for sync again)")
    p.set_defaults(func=run_import)

    q = subparsers.add_parser(
        "repair-swaps", help="detect and undo marker label swaps",
        description="For every bird and body, find frames whose marker distances fit the template better "
                    "under another labelling and relabel them; write the repaired data (.csv: "
                    "Raw3DTrackingData layout, .c3d) and a CSV report of every change.")
    _common(q)
    q.add_argument("--templates", type=Path, help="folder with <bird>.mp templates (default: built from the data)")
    q.add_argument("--tol-mm", type=float, default=6.0, help="largest misfit of an accepted labelling (default 6)")
    q.add_argument("--margin-mm", type=float, default=4.0, help="gain over the recorded labelling (default 4)")
    q.add_argument("--calm-window", type=int, default=100, help="frames in the calm stretch (default 100)")
    q.add_argument("--out", type=Path, required=True, help="repaired mo-cap file (.csv or .c3d)")
    q.add_argument("--report", type=Path, help="CSV report of the changes")
    q.set_defaults(func=run_repair)


def _common(p) -> None:
    p.add_argument("file", type=Path, metavar="FILE", help="Vicon CSV, C3D or Raw3DTrackingData.csv")
    p.add_argument("--rate", type=float, help="expected mo-cap rate, Hz (checked; raw CSV: its rate)")
    p.add_argument("--species", type=Path, help="species TOML (default: pigeon)")
    p.add_argument("--mapping", type=Path,
                   help="CSV label,bird,marker | label,body,marker | label,bird,body,marker overriding name matching")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")


def _load(args):
    species = read_species(args.species) if args.species else default_species()
    mocap = read_mocap(args.file, args.rate)
    mapping = read_mapping(args.mapping, species) if args.mapping else None
    return mocap, assign_markers(mocap.labels, species, mapping)


def _print(args, summary, lines) -> None:
    if args.json:
        print_json(summary)
    else:
        print("\n".join(lines))


def run_import(args) -> int:
    """Read, assign, write; exit code 0."""
    from ..io.pipeline_files import write_raw_tracking  # pandas: deferred, +0.45 s on `pop3d --help`

    mocap, assignment = _load(args)
    written = []
    if args.out:
        raw = to_raw_tracking(mocap, assignment, keep_unassigned=not args.drop_unassigned)
        written.append(write_raw_tracking(args.out, raw))
    kept = []
    if args.templates:
        written_t, kept = _write_templates(mocap, assignment, args.templates, args.calm_window,
                                           args.rebuild_templates)
        written += written_t
    seen = np.isfinite(mocap.points).all(-1).mean(0)
    summary = {"file": str(args.file), "rate": mocap.rate, "first_frame": mocap.first_frame,
               "n_frames": mocap.n_frames, "labels": mocap.labels,
               "seen_fraction": dict(zip(mocap.labels, seen.round(4).tolist())),
               **assignment.summary(), "written": [str(p) for p in written],
               "templates_kept": [str(p) for p in kept]}
    lines = [f"{args.file}: {mocap.n_frames} frames at {mocap.rate:g} Hz from frame {mocap.first_frame}, "
             f"{len(mocap.labels)} markers; birds {', '.join(assignment.birds)}"]
    if assignment.unassigned:
        how = "left out" if args.drop_unassigned else "kept as they are (e.g. the sync object)"
        lines.append("not assigned to a bird, " + how + ": " + ", ".join(assignment.unassigned))
    lines += [f"wrote {p}" for p in written] + [f"kept {p} (already there; --rebuild-templates replaces it)"
                                                for p in kept]
    _print(args, summary, lines)
    return 0


def _write_templates(mocap, assignment, folder, window: int, rebuild: bool):
    """Write ``<bird>.mp`` for every bird without one in ``folder`` (all with ``rebuild``); (written, kept)."""
    from ..io.pipeline_files import write_marker_template  # pandas: deferred, +0.45 s on `pop3d --help`

    folder = Path(folder)
    written, kept = [], []
    for bird in assignment.birds:
        path = inside_root(folder, check_name(bird, "bird", mocap.source or None) + ".mp")
        if path.exists() and not rebuild:
            kept.append(path)
            continue
        tmpl = build_template_for(mocap, assignment, bird, window)
        if tmpl:
            written.append(write_marker_template(path, bird, tmpl))
    return written, kept


def _read_templates(folder, assignment):
    from ..io.pipeline_files import read_marker_template  # pandas: deferred, +0.45 s on `pop3d --help`

    out = {}
    for bird in assignment.birds:
        path = Path(folder) / f"{bird}.mp"
        if not path.exists():
            raise Pop3dError(f"{path}: no template for bird {bird!r}")
        out[bird] = read_marker_template(path, assignment.markers)
    return out


def run_repair(args) -> int:
    """Repair swaps, write data and report; exit code 0."""
    mocap, assignment = _load(args)
    templates = _read_templates(args.templates, assignment) if args.templates else None
    fixed, events, stats = repair_swaps(mocap, assignment, templates, args.tol_mm, args.margin_mm, args.calm_window)
    if args.out.suffix.lower() == ".c3d":
        from ..mocap.c3d import write_c3d  # ezc3d, pandas: deferred, +0.6 s on `pop3d --help`

        write_c3d(args.out, fixed)
    else:
        from ..io.pipeline_files import write_raw_tracking  # pandas: deferred, +0.45 s on `pop3d --help`

        write_raw_tracking(args.out, fixed)
    if args.report:
        write_swap_report(args.report, events)
    summary = {"events": [e.as_dict() for e in events], "bodies": stats, "written": str(args.out)}
    lines = [f"{len(events)} swap(s) repaired"] + [
        f"  {e.bird} {e.body} frames {e.start_frame}-{e.end_frame}: {' '.join(e.labels_before)} <- "
        f"{' '.join(e.labels_after)} (misfit {e.error_before_mm:.1f} -> {e.error_after_mm:.1f} mm)" for e in events]
    amb = {k: v["ambiguous_frames"] for k, v in stats.items() if v["ambiguous_frames"]}
    if amb:
        lines.append("left alone (several labellings fit): " + ", ".join(f"{k} {n} frames" for k, n in amb.items()))
    lines.append(f"wrote {args.out}")
    _print(args, summary, lines)
    return 0
