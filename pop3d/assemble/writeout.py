"""Write an assembled sequence: every file staged, then committed together (``commit_set``)."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

from ..atomic import commit_set
from ..io.layout import TRIAL_RE, sequence_files, workspace_dir
from ..names import check_name, inside_root

__all__ = ["write_assembled"]


def _metadata_text(root: Path, trial: str, birds, mocap_name: str, scratch: Path) -> bytes:
    from ..io.metadata import METADATA_NAME, read_metadata, write_metadata

    meta = root / METADATA_NAME
    rows = read_metadata(meta) if meta.exists() else []
    m = TRIAL_RE.match(trial)
    row = {"Sequence": m["seq"], "ViconTrial": mocap_name, "SonyVideoName": "", "IndividualNum": str(len(birds)),
           "Date": m["date"], "Subjects": list(birds)}
    rows = sorted([r for r in rows if r["Sequence"] != row["Sequence"]] + [row], key=lambda r: int(r["Sequence"]))
    return write_metadata(scratch / METADATA_NAME, rows).read_bytes()


def write_assembled(root, trial: str, raw, species, mi, cams, syncs, signals, reports):
    """Write the sequence ``root/PigeonNN/<trial>``; returns (sequence folder, written paths).

    Files: metadata row (``Pop3DMetadata.csv``, merged), per camera the video and the
    Intrinsics / Extrinsics / SyncArray pickles, ``POP3DAP_Data/Data/Raw3DTrackingData.csv``
    (the sync object kept), ``<bird>.mp``, ``POP3DAP_Data/species.toml``, the sidecar
    ``POP3DAP_Data/pop3d_sequence.json`` (species file, image sizes, the assembly report).
    """
    from ..mocap.assign import to_raw_tracking
    from ..calib.ledsync import write_sync_array
    from ..io.calibration import SIDECAR, write_camera_pickles
    from ..io.pipeline_files import raw_tracking_path, write_marker_template, write_raw_tracking
    from ..species import write_species

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    birds = [check_name(b, "bird", raw.mocap) for b in mi.assignment.birds]
    seq_rel = Path("Pigeon%02d" % len(birds)) / trial
    seq_dir = inside_root(root, str(seq_rel))
    staged: dict[Path, Path] = {}  # final path -> scratch file
    rounding = {}
    with tempfile.TemporaryDirectory(prefix=".pop3d-assemble-", dir=root) as tmp:
        scratch = Path(tmp) / seq_rel
        for cam, res, signal in zip(cams, syncs, signals):
            f, s = sequence_files(seq_dir, trial, cam.name), sequence_files(scratch, trial, cam.name)
            s["sync"].parent.mkdir(parents=True, exist_ok=True)
            write_camera_pickles(cam, s["intrinsics"], s["extrinsics"])
            rounding[cam.name] = write_sync_array(s["sync"], res, 3, signal.size, span=True)
            staged.update({f[k]: s[k] for k in ("intrinsics", "extrinsics", "sync")})
            staged[f["video"]] = raw.videos[cam.name]
        raw_csv = raw_tracking_path(scratch)
        write_raw_tracking(raw_csv, to_raw_tracking(mi.mocap, mi.assignment, keep_unassigned=True))
        staged[raw_tracking_path(seq_dir)] = raw_csv
        for bird in birds:
            p = raw_csv.parent / f"{bird}.mp"
            write_marker_template(p, bird, mi.templates[bird])
            staged[raw_tracking_path(seq_dir).parent / p.name] = p
        sp = workspace_dir(scratch) / "species.toml"
        write_species(species, sp)
        staged[workspace_dir(seq_dir) / "species.toml"] = sp
        side = scratch.joinpath(*SIDECAR)
        side.write_text(json.dumps({
            "species_file": "species.toml", "image_size": {c.name: list(c.size) for c in cams},
            "assembled_from": str(raw.root), "sync_rounding_ms": rounding,
            "assembly": [r.as_dict() for r in reports]}, indent=2, default=_json) + "\n")
        staged[seq_dir.joinpath(*SIDECAR)] = side
        meta = _metadata_text(root, trial, birds, raw.mocap.stem, Path(tmp))
        with commit_set(root) as files:
            for final, src in staged.items():
                with files.open(final, "wb") as out, open(src, "rb") as fh:
                    shutil.copyfileobj(fh, out, 1 << 20)
            files.write_bytes(root / "Pop3DMetadata.csv", meta)
            written = list(files.paths)
    return seq_dir, written


def _json(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)
