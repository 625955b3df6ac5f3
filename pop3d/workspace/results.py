"""The one reader and the one writer of each workspace result (methods of :class:`Workspace`).

Each function takes the workspace first (they are bound as ``Workspace`` methods).
Readers record the fingerprint of what they read (``ws.reads``); a missing file
reads as None / False. Frames outside ``0 .. F-1`` are refused naming the file
(:func:`pop3d.workspace.flags.check_frame`), never dropped.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_write, write_text
from ..errors import FormatError
from ..jsonsafe import dumps
from ..annotation.store import read_annotations as parse
from ..annotation.store import read_reference_csv, write_reference_csv
from ..annotation.store import write_annotations as write
from ..pipeline.poses import PoseFits, PoseSeries
from ..review.fixes import fixes_text, load_fixes
from ..review.verdicts import VerdictStore, load_verdicts, verdicts_text
from .flags import Flags, flags_text, read_flags_table

__all__ = ["read_poses", "read_pose_fits", "write_poses", "read_annotations", "write_annotations", "read_reference_annotations",
           "write_reference_annotations", "read_verdicts", "write_verdicts", "rejected_mask",
           "rejected_mask_file",
           "read_fixes", "write_fixes", "read_flags", "write_flags", "read_propagation", "read_checked_propagation",
           "read_propagation_arrays", "write_propagation", "read_qa_report", "write_qa_report"]


# ----- manual clicks -------------------------------------------------------------------
def read_annotations(ws, store) -> bool:
    """Fill an :class:`~pop3d.annotation.store.AnnotationStore` from ``Data/<T>.annotations.csv``.

    Returns False (store unchanged) when there is no such file.
    """
    p = ws.annotations_path
    ws.note_read(p)
    if not p.exists():
        return False
    parse(p, store).redo()
    return True


def write_annotations(ws, store) -> Path:
    """Write every click of ``store`` to ``Data/<T>.annotations.csv``, atomically."""
    return write(ws.path("Data", ws.annotations_path.name), store)


def read_reference_annotations(ws, store) -> bool:
    """Fill ``store`` from the reference clicks ``Data/<camera>_<T>.csv`` of each of its cameras.

    Returns False (store unchanged) when no camera has such a file.
    """
    found = False
    for cam in store.cameras:
        p = ws.root / "Data" / f"{cam}_{ws.trial}.csv"
        ws.note_read(p)
        if p.exists():
            read_reference_csv(p, store, cam).redo()
            found = True
    return found


def write_reference_annotations(ws, store) -> list[Path]:
    """Write ``Data/<camera>_<T>.csv`` (the reference format; "not visible" is not stored) per camera."""
    return [write_reference_csv(ws.path("Data", f"{cam}_{ws.trial}.csv"), store, cam) for cam in store.cameras]


# ----- poses ----------------------------------------------------------------------------
def read_poses(ws):
    """The poses ``pop3d poses`` wrote (``Data/<T>.poses.npz``) as a PoseSeries, or None without a file."""
    p = ws.poses_path
    ws.note_read(p)
    if not p.exists():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            return PoseSeries(list(z["birds"].tolist()), list(z["bodies"].tolist()), z["frames"], z["R"], z["t"],
                              z["residual"], z["n_markers"], z["frames"].copy(), list(z["problems"].tolist()),
                              _deviation(z, p))
    except (OSError, ValueError, KeyError) as exc:
        raise FormatError(p, f"unreadable poses ({exc}); delete it to fit the poses again") from None


def read_pose_fits(ws) -> PoseFits | None:
    """The fits of ``Data/<T>.poses.npz`` (birds, bodies, frames, residuals, problems) without its
    rotations and translations (most of its bytes), or None without a file. Not recorded in
    ``ws.reads``: QA reuses it as a cache of the raw tracking and the templates, which it records."""
    p = ws.poses_path
    if not p.exists():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            return PoseFits(list(z["birds"].tolist()), list(z["bodies"].tolist()), z["frames"], z["residual"],
                            list(z["problems"].tolist()), _deviation(z, p))
    except (OSError, ValueError, KeyError) as exc:
        raise FormatError(p, f"unreadable poses ({exc}); delete it to fit the poses again") from None


def _deviation(z, path) -> np.ndarray | None:
    """The poses file's (T, B, NB) marker distance deviations (mm), or None in a file written without them."""
    if "deviation" not in z.files:
        return None
    dev = z["deviation"]
    if dev.shape != z["residual"].shape or dev.dtype.kind != "f":
        raise FormatError(path, f"deviation has shape {dev.shape} ({dev.dtype}), not the residual's "
                                f"{z['residual'].shape}", column="deviation")
    return dev


def write_poses(ws, poses) -> Path:
    """Write a PoseSeries to ``Data/<T>.poses.npz``, atomically."""
    p = ws.path("Data", ws.poses_path.name)
    with atomic_write(p, "wb") as fh:
        extra = {} if poses.deviation is None else {"deviation": poses.deviation}
        np.savez(fh, R=poses.R, t=poses.t, residual=poses.residual, n_markers=poses.n_markers,
                 frames=poses.frames, birds=np.array(poses.birds), bodies=np.array(poses.bodies),
                 problems=np.array(poses.problems, dtype=str), **extra)
    return p


# ----- verdicts -------------------------------------------------------------------------
def read_verdicts(ws, store, n_frames: int | None = None) -> bool:
    """Fill a :class:`~pop3d.review.verdicts.VerdictStore` from ``QA/verdicts.csv`` (False: no file)."""
    p = ws.verdicts_path
    ws.note_read(p)
    if not p.exists():
        return False
    load_verdicts(p, store, n_frames=n_frames)
    return True


def write_verdicts(ws, store) -> Path:
    """Write every verdict of ``store`` to ``QA/verdicts.csv``, atomically."""
    return write_text(ws.path("QA", "verdicts.csv"), verdicts_text(store))


def rejected_mask(ws, birds, species, n_frames: int):
    """(F, B, K) bool: keypoints with a ``reject`` verdict, or None without ``QA/verdicts.csv``.

    ``body_part`` is a keypoint, a body prefix (all its keypoints) or empty (every keypoint);
    verdict synonyms are those of :func:`pop3d.review.verdicts.normalise_verdict`.
    """
    ws.note_read(ws.verdicts_path)
    if not ws.verdicts_path.exists():
        return None
    return rejected_mask_file(ws.verdicts_path, birds, species, n_frames)


def rejected_mask_file(path: str | Path, birds, species, n_frames: int) -> np.ndarray:
    """:func:`rejected_mask` of one verdicts file (the parser of :mod:`pop3d.review.verdicts`)."""
    kps = list(species.keypoint_names)
    store = VerdictStore(list(birds), [b.prefix for b in species.bodies] + kps)
    load_verdicts(path, store, n_frames)
    kb = np.asarray(species.keypoint_body)
    prefixes = {b.prefix: i for i, b in enumerate(species.bodies)}
    out = np.zeros((int(n_frames), len(birds), len(kps)), bool)
    for frame, bird, part, verdict, _ in store.rows():
        if verdict != "reject":
            continue
        if part == "":
            sel = np.ones(len(kps), bool)
        elif part in prefixes:
            sel = kb == prefixes[part]
        else:
            sel = np.array([k == part for k in kps])
        out[frame, list(birds).index(bird)] |= sel
    return out


# ----- fixes ----------------------------------------------------------------------------
def read_fixes(ws, store, n_frames: int | None = None) -> bool:
    """Fill a :class:`~pop3d.review.fixes.FixStore` from ``QA/fixes.csv`` (False: no file)."""
    p = ws.fixes_path
    ws.note_read(p)
    if not p.exists():
        return False
    load_fixes(p, store, n_frames=n_frames)
    return True


def write_fixes(ws, store) -> Path:
    """Write every fix of ``store`` to ``QA/fixes.csv``, atomically."""
    return write_text(ws.path("QA", "fixes.csv"), fixes_text(store))


# ----- QA flags -------------------------------------------------------------------------
def read_flags(ws, birds, species, n_frames: int | None = None) -> Flags | None:
    """The QA flags of ``QA/flags.csv`` (:class:`~pop3d.workspace.flags.Flags`), or None without one."""
    p = ws.flags_path
    ws.note_read(p)
    if not p.exists():
        return None
    return read_flags_table(p, birds, species, n_frames)


def write_flags(ws, table, files=None, name: str = "flags.csv") -> Path:
    """Write a flags table (DataFrame, ``frame,bird,body_part,reason,score``) to ``QA/<name>``.

    ``name``: ``flags.csv`` (the reviewer's flags) or ``gesd_filter.csv`` (the paper's GESD filter).
    ``files``: a :class:`pop3d.atomic.FileSet` to stage it in (committed with the set).
    """
    p = ws.path("QA", name)
    if files is not None:
        files.write_text(p, flags_text(table))
        return p
    return write_text(p, flags_text(table))


# ----- propagation ----------------------------------------------------------------------
def read_propagation_arrays(ws, checks: list | None = None):
    """What ``pop3d propagate`` wrote: (Propagation, camera names), or (None, None) without a file.

    ``checks``: map the large arrays, their CRC check appended to this list
    (:func:`pop3d.pipeline.outputs.read_propagation_npz`)."""
    p = ws.propagation_path
    ws.note_read(p)
    if not p.exists():
        return None, None
    from ..pipeline.outputs import (
        read_propagation_npz,  # pandas: deferred, +0.45 s on `pop3d --help` (via pop3d.io.csvtable)
    )

    return read_propagation_npz(p, checks)


def write_propagation(ws, prop, cam_names, provenance: dict | None = None, files=None) -> Path:
    """Write ``Annotation/<T>.propagation.npz`` (see :mod:`pop3d.pipeline.outputs`), atomically
    (``files``: a FileSet to stage it in)."""
    from ..pipeline.outputs import (
        write_propagation_npz,  # pandas: deferred, +0.45 s on `pop3d --help` (via pop3d.io.csvtable)
    )

    return write_propagation_npz(ws.path("Annotation", ws.propagation_path.name), prop, cam_names, provenance,
                                 files=files)


def read_propagation(ws, seq, checks: list | None = None):
    """pop3d's propagated results laid onto the sequence's frames, birds, points and cameras.

    ``checks``: a list to read lazily: the arrays are memory-mapped (copy-on-write) when the
    file is in the sequence's order, as ``pop3d run`` writes it, and the CRC check of the
    mapped members is appended to the list for the caller to run (``verify(cancelled=None)``,
    raising FormatError). Everything else is checked now.

    Returns
    -------
    points3d : (F, B, P, 3) float64 world mm, NaN = missing (birds absent from the file too)
    points2d : (C, F, B, P, 2) float64 px
    bbox : (C, F, B, 4) float64 px
    All three None when the workspace has no ``Annotation/<T>.propagation.npz``.

    Raises
    ------
    FormatError
        The file does not read, names a bird, point or camera the sequence lacks
        (or lacks one of its points or cameras), or has frames outside ``0 .. F-1``.
    """
    path = ws.propagation_path
    try:
        prop, cams = read_propagation_arrays(ws, checks)
    except (OSError, ValueError, KeyError) as exc:
        if isinstance(exc, FormatError):
            raise
        raise FormatError(path, f"unreadable propagation results ({exc})") from None
    if prop is None:
        return None, None, None
    F, birds, pts = int(seq.points3d.shape[0]), list(seq.birds), list(seq.point_names)
    extra = sorted(set(prop.birds) - set(birds))
    if extra:
        raise FormatError(path, f"birds {extra} are not in the sequence", column="birds")
    try:
        pi = [list(prop.point_names).index(n) for n in pts]
        ci = [list(cams).index(c.name) for c in seq.cameras]
    except ValueError as exc:
        raise FormatError(path, f"does not match the sequence ({exc})", column="point_names/cameras") from None
    rows = np.asarray(prop.frames, np.int64)
    bad = (rows < 0) | (rows >= F)
    if bad.any():
        raise FormatError(path, f"frame {int(rows[bad][0])} is outside 0..{F - 1} (the sequence's video "
                          "frames)", column="frames")
    bi = np.array([birds.index(b) for b in prop.birds], np.int64)
    C, B, P = len(ci), len(birds), len(pts)
    if np.shape(prop.points2d) == (C, F, B, P, 2) and np.shape(prop.points3d) == (F, B, P, 3) \
            and all(np.array_equal(a, np.arange(n)) for a, n in ((rows, F), (bi, B), (pi, P), (ci, C))):
        # already in the sequence's order (what pop3d run writes): no copy
        return (np.asarray(prop.points3d, np.float64), np.asarray(prop.points2d, np.float64),
                np.asarray(prop.bbox, np.float64))
    p3, p2, box = np.full((F, B, P, 3), np.nan), np.full((C, F, B, P, 2), np.nan), np.full((C, F, B, 4), np.nan)
    p3[rows[:, None], bi[None]] = prop.points3d[:, :, pi]
    p2[:, rows[:, None], bi[None]] = prop.points2d[ci][:, :, :, pi]
    box[:, rows[:, None], bi[None]] = prop.bbox[ci]
    return p3, p2, box


def read_checked_propagation(ws, seq):
    """:func:`read_propagation` with the large arrays memory-mapped (copy-on-write) and their
    CRC-32 checked now, before any value is used: what a step that reads every value wants.

    At 36,000 frames x 10 birds (609 MB) this takes 0.2-0.3 s instead of 1.3-2.2 s: the pages
    come from the page cache as they are touched instead of being copied into fresh memory.
    Same returns and errors as :func:`read_propagation` (a CRC-32 mismatch included).
    """
    checks: list = []
    arrays = read_propagation(ws, seq, checks)
    for verify in checks:
        verify()
    return arrays


# ----- QA report ------------------------------------------------------------------------
def read_qa_report(ws) -> dict | None:
    """``QA/qa_report.json`` as a dict, or None without one."""
    p = ws.qa_report_path
    ws.note_read(p)
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise FormatError(p, f"not a JSON report ({exc})") from None


def write_qa_report(ws, report: dict, files=None) -> Path:
    """Write ``QA/qa_report.json`` (``files``: a FileSet to stage it in)."""
    p = ws.path("QA", "qa_report.json")
    text = dumps(report) + "\n"
    if files is not None:
        files.write_text(p, text)
        return p
    return write_text(p, text)
