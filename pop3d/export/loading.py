"""Read export sources from sequence folders or a dataset root.

Keypoints come from the sequence's workspace when ``pop3d run`` has written
propagated results there (the native ``<workspace>/Annotation/<T>.propagation.npz``,
else ``<workspace>/Annotation/<T>-CamN-Keypoint2D.csv`` and ``-Keypoint3D.csv``,
the published layout), else from the published ``Annotation/`` files. QA marks
come from ``<workspace>/QA/flags.csv`` (every flagged frame is excluded) and
``<workspace>/QA/verdicts.csv`` (``reject`` and its synonyms, see
:func:`pop3d.review.verdicts.normalise_verdict`; ``body_part`` is a keypoint name, a
body prefix such as ``hd``, or empty/``all``). Manual corrections in
``<workspace>/QA/fixes.csv`` (:mod:`pop3d.review.fixes`) are laid over the keypoints
(a ``fix`` verdict is therefore not a rejection). Every workspace file is read through
:class:`pop3d.workspace.Workspace` (one reader each; frames outside the sequence are
refused naming the file).
Ground-truth visibility of synthetic sessions is used when the session has it
(``GroundTruth/visibility.npz`` with a ``visibility`` (C, F, B, K) array: codes 0/1/2,
or booleans as ``pop3d synth`` writes them, True = seen, False = hidden).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..errors import FormatError, Pop3dError
from ..workspace import Workspace
from ..workspace.results import rejected_mask_file
from .source import ExportSource, build_source

__all__ = ["load_source", "load_sources", "read_verdicts"]


def load_sources(path, species=None, workspace=None, sequences=None,
                 filtered: bool = False, keep_sequence: bool = True) -> list[ExportSource]:
    """Every sequence below ``path`` (a sequence folder or a dataset root).

    Parameters
    ----------
    path : Path, a sequence folder or a dataset root.
    species : Species, optional
    workspace : Path, optional, the workspace of a single sequence.
    sequences : iterable of str, optional
        Keep these sequences only: trial names (``Sequence5_n05_01072022``) or numbers (``5``).
    filtered : bool
        Use the published ``Keypoint2DFiltered`` (GESD-filtered) 2D instead of ``Keypoint2D``.
    keep_sequence : bool
        Keep the sequence read on each source (``ExportSource.sequence``: only the
        3D-POP layout writer needs it); False saves its memory and the boxes it needs.
    """
    from ..io.dataset import resolve_sequence_dir
    from ..io.metadata import find_sequences

    path = Path(path)
    if not path.exists():
        raise Pop3dError(f"{path}: no such file or folder")
    if (path / "CalibrationInfo").is_dir() or (path / "Annotation").is_dir():
        seqs = [path]
    else:
        seqs = [p for p in find_sequences(path) if p.exists()]
        if not seqs:
            resolve_sequence_dir(path)          # raises the reader's clear message
    if sequences is not None:
        seqs = _pick(seqs, sequences)
    if workspace is not None and len(seqs) > 1:
        raise Pop3dError("--workspace names one sequence's workspace; give one sequence folder")
    return [load_source(p, species, workspace, filtered, keep_sequence) for p in seqs]


def _pick(seqs, wanted) -> list[Path]:
    """Sequence folders named (or numbered) in ``wanted``, in dataset order."""
    wanted = [str(w).strip() for w in wanted]
    number = {p: p.name.split("_")[0].removeprefix("Sequence") for p in seqs}
    out = [p for p in seqs if p.name in wanted or number[p] in wanted]
    known = {p.name for p in seqs} | set(number.values())
    missing = [w for w in wanted if w not in known]
    if missing:
        raise Pop3dError(f"unknown sequence(s) {', '.join(missing)}; known: "
                         f"{', '.join(p.name for p in seqs)}")
    return out


def load_source(path, species=None, workspace=None, filtered: bool = False,
                keep_sequence: bool = True) -> ExportSource:
    """One sequence, with propagated keypoints, visibility and QA marks when present.

    With pop3d's propagation in the workspace (and not ``filtered``) no published table
    values are read (the frame count comes from the Keypoint2D tables): the keypoints,
    3D and boxes come from the workspace.
    """
    seq = _read(path, species, workspace, filtered)
    ws = Workspace(seq.path, workspace)
    inputs = [p for c in seq.camera_names for p in _published_files(seq, c)]
    p2, p3, used = _propagated(seq, ws)
    if filtered and not used:
        if seq.points2d_filtered is None:
            raise Pop3dError(f"{seq.path}: --filtered: no Keypoint2DFiltered CSVs")
        p2 = seq.points2d_filtered
    if ws.fixes_path.exists():
        p3, p2 = _apply_fixes(seq, p3, p2, ws)
        inputs.append(ws.fixes_path)
    inputs += used
    vis, vis_file = _ground_truth_visibility(seq)
    if vis_file:
        inputs.append(vis_file)
    F, B, K = p3.shape[0], len(seq.birds), len(seq.species.keypoint_names)
    flagged = np.zeros(F, dtype=bool)
    rejected = np.zeros((F, B, K), dtype=bool)
    flags = ws.read_flags(seq.birds, seq.species, F)
    if flags is not None:
        flagged = flags.frame_mask(F)
        inputs.append(ws.flags_path)
    rej = ws.rejected_mask(seq.birds, seq.species, F)
    if rej is not None:
        rejected = rej
        inputs.append(ws.verdicts_path)
    cams = _label_frame_cameras(seq)
    src = build_source(seq.name, seq.species, seq.birds, seq.camera_names,
                       [c.size for c in cams], p2, points3d=p3, cameras=cams,
                       visibility=vis, video_paths=list(seq.video_paths), flagged=flagged,
                       rejected=rejected, path=Path(seq.path),
                       recording=seq.metadata.get("ViconTrial") or None,
                       inputs=[Path(p) for p in inputs if Path(p).exists()])
    if keep_sequence:
        exported = bool(used) or ws.fixes_path.exists()
        src.sequence = _exported_sequence(seq, p2, p3) if exported else seq
        src.layout_on_disk = not exported and seq.points2d_filtered is None and not filtered
    src.keypoint_source = "propagated" if used else "published"
    _template_status(src, ws.root)
    return src


def _read(path, species, workspace, filtered: bool):
    """The sequence, read as far as the export needs it.

    When the workspace has pop3d's propagation (and not ``filtered``),
    ``read_sequence(tables="none")`` (no table values: the frame counts from the Keypoint2D
    line counts; the propagation supersedes the published points). Else the published
    2D and 3D only (``tables="points"``; a kept sequence's filtered 2D and boxes are read
    by the 3D-POP layout writer, one camera at a time), or every table when ``filtered``.
    """
    import pop3d

    from ..io.dataset import resolve_sequence_dir

    probe = Workspace(resolve_sequence_dir(path), workspace)
    if probe.propagation_path.exists() and not filtered:
        tables = "none"
    else:
        tables = "all" if filtered else "points"
    return pop3d.read_sequence(path, species=species, tables=tables)


def _label_frame_cameras(seq) -> list:
    """Cameras sized as the calibration (and keypoints) were made for.

    ``read_sequence`` sizes a camera by its video; the sidecar's ``image_size`` is
    the size the keypoints refer to. Where they differ, the export checks the video
    against it (:mod:`pop3d.export.resolution`).
    """
    from ..camera import Camera
    from ..io.calibration import read_sidecar

    sizes = read_sidecar(seq.path).get("image_size", {}) if seq.path else {}
    out = []
    for cam in seq.cameras:
        size = sizes.get(cam.name)
        if size and tuple(int(v) for v in size) != tuple(cam.size):
            cam = Camera(cam.K, cam.dist, cam.rvec, cam.tvec, tuple(int(v) for v in size),
                         cam.name)
        out.append(cam)
    return out


def _exported_sequence(seq, p2, p3):
    """The sequence with the points the export uses (for the 3D-POP layout writer)."""
    from ..bbox import published_bbox

    box = np.stack([published_bbox(p2[c], seq.species.point_is_marker)
                    for c in range(len(seq.cameras))])
    return dataclasses.replace(seq, points2d=p2, points3d=p3, points2d_filtered=None, bbox=box)


def _template_status(src, ws: Path) -> None:
    """Attach the uncertain keypoints of ``Data/<trial>.template_status.csv`` (if any)."""
    from .template_status import read_template_status, status_path

    p = status_path(ws, src.name)
    if p.exists():
        src.uncertain = read_template_status(p, src.birds, src.keypoint_names)["uncertain"]
        src.status_file = p
        src.inputs.append(p)


def _apply_fixes(seq, p3, p2, ws):
    """Lay the manual corrections of ``QA/fixes.csv`` over the keypoints."""
    from ..review.fixes import FixStore, apply_fixes

    store = FixStore(seq.birds, seq.species.keypoint_names)
    ws.read_fixes(store, seq.n_frames)
    return apply_fixes(p3, p2, seq.cameras, seq.species.keypoint_point_index, store,
                       birds=seq.birds)


def _published_files(seq, cam) -> list[Path]:
    from ..io.layout import sequence_files

    f = sequence_files(seq.path, seq.name, cam)
    return [f[k] for k in ("intrinsics", "extrinsics", "keypoint2d", "keypoint3d")]


def _propagated(seq, ws: Workspace):
    """(points2d (C,F,B,P,2), points3d (F,B,P,3), files used) from the workspace, else published."""
    from ..io.csvtable import read_table
    from ..io.layout import parse_point_columns

    ann = ws.root / "Annotation"
    p3, p2, _ = ws.read_checked_propagation(seq)  # mapped, CRC-32 checked
    if p3 is not None:
        return p2, p3, [ws.propagation_path]
    files2d = [ann / f"{seq.name}-{c}-Keypoint2D.csv" for c in seq.camera_names]
    file3d = ann / f"{seq.name}-{seq.camera_names[0]}-Keypoint3D.csv"
    if not (file3d.exists() and all(f.exists() for f in files2d)):
        return seq.points2d, seq.points3d, []
    F = seq.n_frames
    pts = seq.species.point_names

    def fill(path, coords):
        t = read_table(path)
        out = np.full((F, len(seq.birds), len(pts), len(coords)), np.nan)
        idx, _ = parse_point_columns(t.columns, seq.birds, pts, coords)
        ok = (idx[:, 0] >= 0)
        rows = t.frames
        if rows.size and (rows.min() < 0 or rows.max() >= F):
            raise FormatError(path, f"frame outside 0..{F - 1}", column="frame")
        bi, pi, ci = idx[ok].T
        out[rows[:, None], bi[None], pi[None], ci[None]] = t.values[:, ok]
        return out

    p2 = np.stack([fill(f, "xy") for f in files2d])
    return p2, fill(file3d, "xyz"), files2d + [file3d]


def _ground_truth_visibility(seq):
    """(C, F, B, K) int8 or None, and the file it came from."""
    p = Path(seq.path) / "GroundTruth" / "visibility.npz"
    if not p.exists():
        return None, None
    with np.load(p) as z:
        if "visibility" not in z:
            raise FormatError(p, "no 'visibility' array")
        v = np.asarray(z["visibility"])
    want = (len(seq.cameras), seq.n_frames, len(seq.birds), len(seq.species.keypoint_names))
    if v.shape != want:
        raise FormatError(p, f"visibility has shape {v.shape}, expected (C, F, B, K) = {want}")
    if v.dtype == bool:            # pop3d synth: True = seen; False = hidden or outside
        v = np.where(v, 2, 1)      # outside-the-image points become 0 in build_source
    return v.astype(np.int8), p


def read_verdicts(path, birds, species, n_frames: int) -> np.ndarray:
    """(F, B, K) bool: keypoints with a rejecting verdict in a verdicts CSV (the workspace's one reader)."""
    return rejected_mask_file(path, birds, species, n_frames)
