"""``pop3d species``: set or show the body plan of a sequence.

    pop3d species set SEQ PLAN.toml|NAME [--json]
    pop3d species show SEQ|PLAN.toml [--json]

``set`` checks the plan against the sequence before writing anything: every
bird's marker template (``<bird>.mp``) and the raw trajectories
(``Raw3DTrackingData.csv``, header only) must have every marker of every rigid body
of the plan, and the published ``Annotation/`` tables, if any, must have exactly
the plan's point columns. Then ``species.toml`` and the sidecar (``pop3d_sequence.json``,
``species_file``) are written as one commit in the sequence's data folder, so
``pop3d.read_sequence`` and every step use the plan from then on. ``NAME`` is a
shipped plan (``resources/species/NAME.toml``: pigeon, songbird, one-body).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from .._paths import resource_path
from ..atomic import commit_set
from ..errors import Pop3dError
from ..io.calibration import SIDECAR, read_sidecar
from ..io.layout import workspace_dir
from ..names import check_name
from ..pipeline.poses import marker_labels
from ..species import read_species, write_species
from . import print_json

__all__ = ["register", "resolve_plan", "check_plan_against_mocap", "set_species"]


def register(sub) -> None:
    p = sub.add_parser("species", help="set or show a sequence's body plan (species file)",
                       description=__doc__.split("\n\n")[0])
    ss = p.add_subparsers(dest="species_command", metavar="ACTION", parser_class=type(p))
    s = ss.add_parser("set", help="check a body plan against the sequence's mo-cap and make it the sequence's")
    s.add_argument("sequence", type=Path, help="sequence folder")
    s.add_argument("plan", help="species TOML file, or the name of a shipped plan (pigeon, songbird, one-body)")
    s.add_argument("--json", action="store_true", help="print a JSON summary")
    s.set_defaults(func=_cmd_set)
    w = ss.add_parser("show", help="the body plan of a sequence (or of a species TOML) and whether its mo-cap fits")
    w.add_argument("target", type=Path, help="sequence folder or species TOML file")
    w.add_argument("--json", action="store_true", help="print a JSON summary")
    w.set_defaults(func=_cmd_show)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def resolve_plan(text: str):
    """A :class:`~pop3d.species.Species` from a TOML path or a shipped plan's name; and its source path."""
    p = Path(text)
    if p.suffix.lower() == ".toml" or p.exists():
        return read_species(p), p
    name = check_name(text, "species name")
    try:
        src = resource_path("species", f"{name}.toml")
    except FileNotFoundError:
        shipped = sorted(q.stem for q in resource_path("species", "pigeon.toml").parent.glob("*.toml"))
        raise Pop3dError(f"no species file {text!r} and no shipped plan of that name "
                         f"(shipped: {', '.join(shipped)})") from None
    return read_species(src), src


def check_plan_against_mocap(seq_dir, species, birds) -> dict:
    """Check that every bird's mo-cap has every marker of every rigid body of ``species``.

    Returns {"birds": [...], "markers": n, "raw_labels": bool}; raises :class:`Pop3dError`
    naming the bird, body and marker when one is missing (nothing is written then).
    """
    from ..io.pipeline_files import (  # pandas: deferred, +0.45 s on `pop3d --help`
        marker_template_path,
        raw_tracking_path,
        read_marker_template,
        read_raw_tracking_labels,
    )

    raw = raw_tracking_path(seq_dir)
    labels = read_raw_tracking_labels(raw) if raw.exists() else None
    missing = []
    for bird in birds:
        mp = marker_template_path(seq_dir, bird)
        if not mp.exists():
            raise Pop3dError(f"{mp}: no marker template for bird {bird}: cannot check the plan's rigid bodies")
        for body in species.bodies:
            try:
                read_marker_template(mp, markers=list(body.markers))
            except Pop3dError as exc:
                raise Pop3dError(f"the plan does not fit bird {bird}'s mo-cap: body {body.name!r} ({body.prefix}): "
                                 f"{' '.join(str(exc).split())}") from None
            if labels is not None:
                missing += [f"{bird} {body.prefix} {m}" for m in body.markers
                            if marker_labels(labels, bird, m) is None]
    if missing:
        raise Pop3dError(f"{raw}: the plan's markers are not in the raw mo-cap: {', '.join(missing[:6])}"
                         + (f" and {len(missing) - 6} more" if len(missing) > 6 else ""))
    return {"birds": list(birds), "markers": sum(len(b.markers) for b in species.bodies),
            "raw_labels": labels is not None}


def set_species(seq_dir, species) -> dict:
    """Check ``species`` against the sequence's mo-cap, then write ``species.toml`` + the sidecar as one commit.

    Returns the summary (files written, the mo-cap check, problems reading the sequence with the plan).
    """
    from ..io.dataset import read_sequence  # pandas: deferred, +0.45 s on `pop3d --help`

    seq = read_sequence(seq_dir, species=species, tables="2d")  # birds; the published 2D read with the plan
    check = check_plan_against_mocap(seq.path, species, seq.birds)
    mismatch = [p for p in seq.problems if "unknown column" in p or "expected column" in p]
    if mismatch:
        raise Pop3dError(f"{seq.path}: the published Annotation tables do not follow plan {species.name!r}: "
                         f"{mismatch[0]}" + (f" (and {len(mismatch) - 1} more)" if len(mismatch) > 1 else ""))
    seq_path = Path(seq.path or seq_dir)  # a sequence read from disk has its folder
    side = read_sidecar(seq_path)
    side["species_file"] = "species.toml"
    root = workspace_dir(seq_path)
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        text = write_species(species, Path(tmp) / "species.toml").read_text(encoding="utf-8")
    with commit_set(root) as files:
        sp_path = files.write_text(root / "species.toml", text)
        side_path = files.write_text(seq_path.joinpath(*SIDECAR), json.dumps(side, indent=2) + "\n")
    back = read_sequence(seq.path, tables="2d").species
    if back != species:
        raise Pop3dError(f"{sp_path}: written, but the sequence reads another plan back ({back.name})")
    return {"sequence": str(seq.path), "species": species.name, "files": [str(sp_path), str(side_path)],
            "mocap": check}


def _describe(species) -> dict:
    return {"name": species.name,
            "bodies": [{"name": b.name, "prefix": b.prefix, "markers": list(b.markers),
                        "keypoints": [k.name for k in species.keypoints if k.body == b.prefix]}
                       for b in species.bodies],
            "keypoints": list(species.keypoint_names), "skeleton": [list(e) for e in species.skeleton],
            "flip_pairs": [list(e) for e in species.flip_pairs]}


def _print_plan(d: dict) -> None:
    print(f"species {d['name']}: {len(d['bodies'])} rigid bodies, {len(d['keypoints'])} keypoints, "
          f"{len(d['skeleton'])} skeleton edges, {len(d['flip_pairs'])} left/right pairs")
    for b in d["bodies"]:
        print(f"  {b['name']} ({b['prefix']}): markers {', '.join(b['markers'])}; "
              f"keypoints {', '.join(b['keypoints']) or '-'}")


def _cmd_set(args) -> int:
    species, src = resolve_plan(args.plan)
    res = set_species(args.sequence, species)
    res["source"] = str(src)
    if args.json:
        print_json({**res, "plan": _describe(species)})
        return 0
    _print_plan(_describe(species))
    print(f"set for {res['sequence']} ({len(res['mocap']['birds'])} birds' mo-cap checked): "
          f"{', '.join(res['files'])}")
    return 0


def _cmd_show(args) -> int:
    target = args.target
    if target.suffix.lower() == ".toml":
        species, source, fit = resolve_plan(str(target))[0], str(target), None
    else:
        from ..io.dataset import read_sequence  # pandas: deferred, +0.45 s on `pop3d --help`

        seq = read_sequence(target, tables="2d")
        species = seq.species
        sp_file = read_sidecar(seq.path or target).get("species_file")
        source = sp_file or "default (pigeon)"
        try:
            fit = check_plan_against_mocap(seq.path, species, seq.birds)
            fit["ok"] = True
        except Pop3dError as exc:
            fit = {"ok": False, "error": " ".join(str(exc).split())}
    d = {**_describe(species), "source": source, "mocap": fit}
    if args.json:
        print_json(d)
        return 0
    _print_plan(d)
    print(f"  from {source}")
    if fit is not None:
        print("  mo-cap: " + ("every marker of every body found" if fit["ok"] else fit["error"]))
    return 0
