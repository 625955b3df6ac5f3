"""Read and write a sequence in the published 3D-POP layout.

``read_sequence(path)`` accepts a sequence folder (``PigeonNN/SequenceS_nNN_DDMMYYYY``)
or a dataset root holding exactly one sequence. ``write_sequence(seq, path)``
writes a sequence folder (if ``path`` is named like a trial) or a dataset root
(``path/PigeonNN/<trial>`` plus a merged ``Pop3DMetadata.csv``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import FormatError, Pop3dError
from ..names import check_name, inside_root
from ..pickles import dumps_pickle
from ..sequence import Sequence
from ..species import Species, default_species
from .calibration import (DEFAULT_SIZE, SIDECAR, read_extrinsics, read_intrinsics, read_sidecar,
                          read_sync, video_size)
from .csvtable import read_table, table_extent, write_table
from .layout import (TRIAL_RE, workspace_dir, columns_2d, columns_3d, columns_bbox, infer_birds,
                     sequence_files)
from .metadata import (METADATA_NAME, find_sequences, metadata_row_for, read_metadata,
                       write_metadata)
from .seqtables import (Landed, TableJob, frame_count, lay_table, read_jobs, same_bytes, table_jobs,
                        twin_of)

__all__ = ["read_sequence", "write_sequence", "resolve_sequence_dir", "camera_names", "read_camera_table"]


def resolve_sequence_dir(path) -> Path:
    """The sequence folder for a path that is a sequence folder or a one-sequence root."""
    path = Path(path)
    if not path.exists():
        raise Pop3dError(f"{path}: no such file or folder")
    path = path.resolve()  # '.' or 'seq/..' must still give the trial name
    if (path / "CalibrationInfo").is_dir() or (path / "Annotation").is_dir():
        return path
    if (path / METADATA_NAME).exists() or path.is_dir():
        seqs = [p for p in find_sequences(path) if p.exists()]
        if len(seqs) == 1:
            return seqs[0]
        if not seqs:
            raise Pop3dError(f"{path}: no sequence folder found")
        names = ", ".join(p.name for p in seqs[:5])
        raise Pop3dError(f"{path}: a dataset root with {len(seqs)} sequences ({names}...); "
                         "give one sequence folder")
    raise Pop3dError(f"{path}: not a sequence folder or dataset root")


def camera_names(seq_dir, trial: str) -> list[str]:
    """Camera names present in a sequence (from the intrinsics pickles or CSVs), numeric order."""
    d = Path(seq_dir)
    pat = re.compile(re.escape(trial) + r"-(Cam\d+)-")
    names = set()
    for sub in ("CalibrationInfo", "Annotation"):
        for p in (d / sub).glob(f"{trial}-Cam*"):
            m = pat.match(p.name)
            if m:
                names.add(check_name(m.group(1), "camera", p))
    return sorted(names, key=lambda n: int(n[3:]))


def _read_camera(seq_dir: Path, trial: str, cam: str, problems: list) -> tuple[Camera, object]:
    f = sequence_files(seq_dir, trial, cam)
    if not f["intrinsics"].exists() or not f["extrinsics"].exists():
        missing = [str(f[k]) for k in ("intrinsics", "extrinsics") if not f[k].exists()]
        raise FormatError(missing[0], f"calibration of {cam} is missing (the reference reader "
                                      "would silently use identity; pop3d refuses)")
    K, dist = read_intrinsics(f["intrinsics"])
    rvec, tvec = read_extrinsics(f["extrinsics"])
    size = video_size(f["video"]) if f["video"].exists() else None
    if size is None:
        side = read_sidecar(seq_dir).get("image_size", {}).get(cam)
        if side:
            size = tuple(side)
        else:
            size = DEFAULT_SIZE
            problems.append(f"{cam}: image size unknown (no readable video); assuming 3840x2160")
    sync = None
    if f["sync"].exists():
        sync = read_sync(f["sync"])
    else:
        problems.append(f"{cam}: no SyncArray pickle ({f['sync'].name})")
    return Camera(K, dist, rvec, tvec, size, cam), sync


def read_sequence(path, species: Species | None = None, tables: str = "all",
                  workers: int | None = None) -> Sequence:
    """Load a sequence (real or synthetic) in the published layout.

    Parameters
    ----------
    path : str or Path
        Sequence folder, or a dataset root with one sequence.
    species : Species, optional
        Body plan; default: the sidecar's species file if any, else pigeon.
    tables : "all", "points", "2d", "3d" or "none"
        ``"2d"``: read only the Keypoint2D tables (they give the frame count and
        the birds, and are validated as always); the 3D and boxes are left NaN
        and the filtered 2D None. ``"points"``: the Keypoint2D and Keypoint3D tables
        (boxes NaN and read-only, filtered 2D None: what an export of the published points needs). ``"none"``: no table values at all, for steps
        that need only calibration, sync and the frame count (``pop3d run``,
        ``pop3d qa`` on a workspace's propagation): the Keypoint2D tables' lengths
        come from their line counts (:func:`pop3d.io.csvtable.table_extent`; a
        table where that is not certain is read in full) and the points are
        read-only all-NaN arrays that take no memory. ``"3d"``: as ``"none"``, plus
        the Keypoint3D table (the gap-fill evaluation of the published mo-cap).
    workers : int, optional
        Threads that parse the tables (default: one per core, at most 4); 1 reads them
        one after the other.

    Returns
    -------
    Sequence
        With ``problems`` listing what was odd but usable.

    Raises
    ------
    Pop3dError / FormatError
        For unusable input, naming the file, line and column.
    """
    if tables not in ("all", "points", "2d", "3d", "none"):
        raise ValueError(f"tables must be 'all', 'points', '2d', '3d' or 'none', got {tables!r}")
    seq_dir = resolve_sequence_dir(path)
    trial = seq_dir.name
    problems: list[str] = []
    if species is None:
        species = _sidecar_species(seq_dir) or default_species()
    points = species.point_names
    meta = metadata_row_for(seq_dir) or {}
    check_name(trial, "sequence", seq_dir)
    if not TRIAL_RE.match(trial):
        problems.append(f"folder name {trial!r} is not SequenceS_nNN_DDMMYYYY")
    cams = camera_names(seq_dir, trial)
    if not cams:
        raise Pop3dError(f"{seq_dir}: no CalibrationInfo/{trial}-CamN-* files")
    files = {c: sequence_files(seq_dir, trial, c) for c in cams}
    present = [c for c in cams if files[c]["keypoint2d"].exists()]
    lengths_only = tables in ("none", "3d")
    extents = {c: table_extent(files[c]["keypoint2d"]) for c in present} if lengths_only else {}
    extents = {c: e for c, e in extents.items() if e is not None}
    tables2d = _read_tables_2d(files, [c for c in present if c not in extents], workers)
    birds = list(meta.get("Subjects") or [])
    if not birds:
        cols = (next(iter(tables2d.values())).columns if tables2d else
                next(iter(extents.values()))[2] if extents else [])
        birds = infer_birds(cols, points, "xy")
        where = next(iter(tables2d.values())).path if tables2d else seq_dir
        for b in birds:
            check_name(b, "bird", where, line=1)
        problems.append("no metadata row: bird IDs taken from the CSV columns")
    cameras, syncs = zip(*(_read_camera(seq_dir, trial, c, problems) for c in cams))
    counts = [len(tables2d[c].frames) if c in tables2d else extents[c][0] if c in extents else 0
              for c in cams]
    n_frames = max([frame_count(tables2d.values())] + [e[1] + 1 for e in extents.values()])
    if len(set(counts)) > 1:
        problems.append(f"cameras have different frame counts {dict(zip(cams, counts))}; "
                        "shorter ones are padded with NaN")
    C, B, P = len(cams), len(birds), len(points)
    videos: list[Path | None] = [files[c]["video"] for c in cams]
    if lengths_only:
        seq = _without_tables(trial, seq_dir, species, birds, cameras, syncs, counts, n_frames,
                              videos, meta, problems)
        if tables == "3d":
            seq.points3d = np.full((n_frames, B, P, 3), np.nan)
            _read_rest(seq, files, {}, workers, problems, ("keypoint3d",))
        return seq
    p2 = np.full((C, n_frames, B, P, 2), np.nan)
    laid = {}
    for ci, c in enumerate(cams):
        if c in tables2d:
            mine: list[str] = []
            rows, vals = lay_table(tables2d.pop(c), "keypoint2d", birds, points, n_frames, mine)
            p2[ci][rows] = vals
            same = rows.size == n_frames and np.array_equal(rows, np.arange(n_frames))
            laid[ci] = Landed(TableJob("keypoint2d", ci, files[c]["keypoint2d"]), rows,
                              p2[ci] if same else p2[ci][rows], mine)  # a view: the table itself is freed
            problems.extend(mine)
        else:
            problems.append(f"{c}: no Keypoint2D CSV")
    # "points": the boxes are left NaN, read-only (no memory: ~46 MB at 36,000 frames x 10 birds x 4 cameras)
    box = np.full((C, n_frames, B, 4), np.nan) if tables != "points" else \
        np.broadcast_to(np.full((), np.nan), (C, n_frames, B, 4))
    seq = Sequence(trial, seq_dir, species, birds, list(cameras),
                   np.full((n_frames, B, P, 3), np.nan), p2, box, None, list(syncs), counts, videos, meta,
                   problems)
    if tables in ("all", "points"):
        kinds = ("keypoint3d", "bbox", "keypoint2d_filtered") if tables == "all" else ("keypoint3d",)
        _read_rest(seq, files, laid, workers, problems, kinds)
    return seq


def _read_rest(seq: Sequence, files, laid: dict, workers, problems: list,
               kinds=("keypoint3d", "bbox", "keypoint2d_filtered")) -> None:
    """The ``kinds`` of tables (3D, boxes, filtered 2D) into ``seq`` (a filtered file equal to its
    Keypoint2D: not parsed)."""
    cams = seq.camera_names
    jobs = table_jobs(files, cams, kinds)
    twins = [twin_of(la, j.path) for j in jobs if j.kind == "keypoint2d_filtered"
             for la in [laid.get(j.camera)] if la is not None and same_bytes(la.job.path, j.path)]
    jobs = [j for j in jobs if all(t.job.path != j.path for t in twins)]
    found: dict[int, list[str]] = {}  # each table's problems, reported in job order
    for la in read_jobs(jobs, seq.birds, seq.point_names, seq.n_frames, workers=workers):
        lay_landed(seq, [la], found.setdefault(jobs.index(la.job), []))  # laid as it lands: one at a time in memory
    for i in sorted(found):
        problems.extend(found[i])
    lay_landed(seq, twins, problems)
    if not any(j.kind == "keypoint3d" for j in jobs):
        problems.append("no Keypoint3D CSV in any camera: 3D left NaN")


def _read_tables_2d(files, cams, workers) -> dict:
    """The Keypoint2D tables of ``cams`` (they give F and the birds), read concurrently."""
    if len(cams) < 2 or workers == 1:
        return {c: read_table(files[c]["keypoint2d"]) for c in cams}
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(workers, thread_name_prefix="read-table") as ex:
        return dict(zip(cams, ex.map(lambda c: read_table(files[c]["keypoint2d"]), cams)))


def lay_landed(seq: Sequence, landed, problems: list, keep: dict | None = None) -> None:
    """Copy landed tables (:class:`pop3d.io.seqtables.Landed`) into ``seq``'s arrays.

    ``keep`` maps a kind (``"keypoint2d"``, ``"keypoint3d"``, ``"bbox"``) to an (F, B) bool
    mask of (frame, bird) pairs to leave as they are (edited since the sequence was
    opened). Allocates ``points2d_filtered`` on the first such table.
    """
    keep = keep or {}
    for la in landed:
        kind, ci = la.job.kind, la.job.camera
        if kind == "keypoint3d":
            dst = seq.points3d
        elif kind == "keypoint2d":
            dst = seq.points2d[ci]
        elif kind == "bbox":
            dst = seq.bbox[ci]
        else:
            if seq.points2d_filtered is None:
                seq.points2d_filtered = np.full(seq.points2d.shape, np.nan)
            dst = seq.points2d_filtered[ci]
        vals = la.values
        held = keep[kind][la.rows] if kind in keep else None
        if held is not None and held.any():
            vals = vals.copy()
            vals[held] = dst[la.rows][held]
        dst[la.rows] = vals
        problems.extend(la.problems)


def _without_tables(trial, seq_dir, species, birds, cameras, syncs, counts, n_frames, videos, meta,
                    problems) -> Sequence:
    """A Sequence whose points are read-only all-NaN views (``tables="none"``)."""
    C, B, P = len(cameras), len(birds), len(species.point_names)
    nan = np.full((), np.nan)
    p2 = np.broadcast_to(nan, (C, n_frames, B, P, 2))
    p3 = np.broadcast_to(nan, (n_frames, B, P, 3))
    box = np.broadcast_to(nan, (C, n_frames, B, 4))
    return Sequence(trial, seq_dir, species, birds, list(cameras), p3, p2, box, None, list(syncs),
                    counts, videos, meta, problems)


def _sidecar_species(seq_dir) -> Species | None:
    from ..species import read_species

    side = read_sidecar(seq_dir)
    sp = side.get("species_file") if isinstance(side, dict) else None
    if sp:
        if not isinstance(sp, str):
            raise FormatError(Path(seq_dir).joinpath(*SIDECAR),
                              f"species_file must be text, got {type(sp).__name__}",
                              column="species_file")
        return read_species(inside_root(workspace_dir(seq_dir), sp))
    return None


def write_sequence(seq: Sequence, path, float_format: str = "%.6f", files=None, points3d=None,
                   camera_arrays=None) -> Path:
    """Write a sequence in the published layout; returns the sequence folder.

    Per camera: Intrinsics/Extrinsics/SyncArray pickles and the four Annotation
    CSVs (blank index column, ``frame``, data; NaN as empty fields). 3D is written
    to every camera's Keypoint3D file, as published. If ``path`` is not named like
    a trial, it is taken as a dataset root and the metadata row is merged into its
    ``Pop3DMetadata.csv``.

    All files are committed together (:func:`pop3d.atomic.commit_set` rooted at
    ``path``): a full disk or a read-only folder leaves the previous files as they
    were, never a mix. Bird and camera names are checked (they become file names).

    Parameters
    ----------
    files : pop3d.atomic.FileSet, optional
        Stage the files in this set (the caller commits it with its own files).
    points3d : (F, B, P, 3) float64, optional
        World mm written instead of ``seq.points3d``.
    camera_arrays : callable, optional
        ``camera_arrays(c)`` -> (points2d (F, B, P, 2) px, filtered (F, B, P, 2) px or None
        (= points2d), bbox (F, B, 4) px) of camera ``c``, written instead of the sequence's:
        one camera's arrays at a time in memory (the 3D-POP export writer).
    """
    from ..atomic import commit_set

    path = Path(path)
    for b in seq.birds:
        check_name(b, "bird", path)
    for cam in seq.cameras:
        check_name(cam.name, "camera", path)
    if files is None:
        with commit_set(path) as fs:
            return write_sequence(seq, path, float_format, fs, points3d, camera_arrays)
    if TRIAL_RE.match(path.name):
        seq_dir = path
    else:
        seq_dir = inside_root(path, "Pigeon%02d" % len(seq.birds), check_name(seq.name, "sequence"))
        _merge_metadata(path, seq, files)
    trial = seq_dir.name
    F = seq.n_frames
    frames = np.arange(F)
    birds, points = seq.birds, seq.point_names
    c2, c3, cb = columns_2d(birds, points), columns_3d(birds, points), columns_bbox(birds)
    v3 = (seq.points3d if points3d is None else points3d).reshape(F, -1)
    for ci, cam in enumerate(seq.cameras):
        p2, filt, box = _sequence_arrays(seq, ci) if camera_arrays is None else camera_arrays(ci)
        f = sequence_files(seq_dir, trial, cam.name)
        files.write_bytes(f["intrinsics"], dumps_pickle((cam.K.copy(), cam.dist.reshape(1, -1).copy())))
        files.write_bytes(f["extrinsics"], dumps_pickle((cam.rvec.reshape(3, 1).copy(),
                                                         cam.tvec.reshape(3, 1).copy())))
        if seq.sync and seq.sync[ci] is not None:
            files.write_bytes(f["sync"], dumps_pickle(seq.sync[ci].to_arrays()))
        write_table(f["keypoint2d"], frames, c2, p2.reshape(F, -1), float_format, files=files)
        write_table(f["keypoint2d_filtered"], frames, c2, (p2 if filt is None else filt).reshape(F, -1),
                    float_format, files=files)
        write_table(f["keypoint3d"], frames, c3, v3, float_format, files=files)
        write_table(f["bbox"], frames, cb, box.reshape(F, -1), float_format, files=files)
    side = read_sidecar(seq_dir)
    side.update({"image_size": {c.name: list(c.size) for c in seq.cameras}})
    files.write_text(seq_dir.joinpath(*SIDECAR), json.dumps(side, indent=2) + "\n")
    return seq_dir


def _sequence_arrays(seq: Sequence, ci: int) -> tuple:
    """(points2d, filtered or None, bbox) of camera ``ci`` (what :func:`write_sequence` writes)."""
    filt = seq.points2d_filtered[ci] if seq.points2d_filtered is not None else None
    return seq.points2d[ci], filt, seq.bbox[ci]


def read_camera_table(seq: Sequence, kind: str, camera: int):
    """One camera's published ``kind`` table on the sequence's frames, birds and points.

    What ``read_sequence(tables="all")`` lays into ``points2d_filtered[camera]``
    (``kind="keypoint2d_filtered"``) or ``bbox[camera]`` (``"bbox"``), read alone.

    Returns
    -------
    (F, B, P, 2) px or (F, B, 4) px float64, NaN = missing; None when the file is missing.
    """
    from .seqtables import read_job

    if seq.path is None:
        raise Pop3dError(f"{seq.name}: a sequence not read from disk has no published tables")
    path = sequence_files(seq.path, seq.name, seq.camera_names[camera])[kind]
    if not path.exists():
        return None
    la = read_job(TableJob(kind, camera, path), seq.birds, seq.point_names, seq.n_frames)
    out = np.full((seq.n_frames,) + la.values.shape[1:], np.nan)
    out[la.rows] = la.values
    return out


def _merge_metadata(root: Path, seq: Sequence, files) -> None:
    meta = root / METADATA_NAME
    rows = read_metadata(meta) if meta.exists() else []
    m = TRIAL_RE.match(seq.name)
    if not m:
        raise Pop3dError(f"cannot write {seq.name!r} into a dataset root: the trial name must be "
                         "SequenceS_nNN_DDMMYYYY")
    row = {"Sequence": m["seq"], "ViconTrial": seq.metadata.get("ViconTrial", ""),
           "SonyVideoName": seq.metadata.get("SonyVideoName", ""),
           "IndividualNum": str(len(seq.birds)), "Date": m["date"], "Subjects": list(seq.birds)}
    rows = [r for r in rows if r["Sequence"] != row["Sequence"]] + [row]
    rows.sort(key=lambda r: int(r["Sequence"]))
    write_metadata(meta, rows, files)
