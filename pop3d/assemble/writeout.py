"""Write an assembled sequence: every file staged, then committed together (``commit_set``)."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..atomic import commit_set
from ..io.layout import TRIAL_RE, sequence_files, workspace_dir
from ..names import check_name, inside_root

__all__ = ["write_assembled", "span_video", "END_REACH"]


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
            rounding[cam.name] = max(write_sync_array(s["sync"], res, 3, signal.size),
                                     span_video(s["sync"], res, signal.size))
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


#: frames at each end of the video an end pair may sit on (the best rounded of them)
END_REACH = 4


def span_video(path, res, n_video_frames: int) -> float:
    """Give the SyncArray at ``path`` a pair at each end of the video that its flashes' pairs leave out.

    A reader has no sync outside the pairs (``SyncMap.video_to_mocap`` is NaN there), and a 10 s recording
    whose last flash is cut by the video's end keeps pairs only up to the flash before (half the video). An
    end whose first or last :data:`END_REACH` frames hold no pair (a flash pair's reach leaves at most 3 out)
    gets one: it lies on the fitted map ``res`` (mo-cap frame = a + b * video frame), on whichever of the first or
    last :data:`END_REACH` video frames beyond the pairs rounds its mo-cap frame best, and only when that
    rounds within what a flash pair may (1 / (2 * (END_REACH - 1)) mo-cap frames, ~1.7 ms at 30 fps / 100 Hz). Returns the largest rounding of
    the pairs added, ms (0 when none).
    """
    from ..pickles import dump_pickle, load_pickle

    video, mocap = (np.asarray(v, np.int64) for v in load_pickle(path))
    added, worst = [], 0.0
    lead = np.arange(END_REACH) if video[0] >= END_REACH else np.empty(0, np.int64)
    tail = np.arange(n_video_frames - END_REACH, n_video_frames) if video[-1] < n_video_frames - END_REACH \
        else np.empty(0, np.int64)
    for cand in (lead, tail):
        if not cand.size:
            continue
        exact = res.a + res.b * cand.astype(np.float64)
        off = np.abs(exact - np.rint(exact))
        k = int(np.argmin(off))
        if off[k] <= 1.0 / (2 * (END_REACH - 1)):
            added.append((int(cand[k]), int(np.rint(exact[k]))))
            worst = max(worst, float(off[k]) / res.rate * 1e3)
    if added:
        pairs = sorted(set(zip(video.tolist(), mocap.tolist())) | set(added))
        dump_pickle((np.array([v for v, _ in pairs], np.int64), np.array([m for _, m in pairs], np.int64)), path)
    return worst


def _json(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)
