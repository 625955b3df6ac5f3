"""Label-swap detection and repair (after Kano et al., as used for 3D-POP).

Mo-cap software sometimes swaps the labels of two markers of a rigid body for
a stretch of frames. Distances between a body's markers are fixed, so a swap
shows as a jump of these distances away from the template's. For every frame,
every permutation of the body's markers is tried and the one whose distances
best fit the template is kept when it beats the recorded labelling by a
margin and fits within the noise tolerance; frames where several labellings
fit equally well (too few markers seen, symmetric bodies) are left alone and
reported as ambiguous.
"""

from __future__ import annotations

import csv
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pop3d.atomic import atomic_write
from pop3d.mocap import MocapData

from .assign import build_templates

__all__ = ["SwapEvent", "distance_jumps", "best_labelling", "repair_body", "repair_swaps", "write_swap_report"]


@dataclass
class SwapEvent:
    """A stretch of frames whose labels were changed.

    Attributes
    ----------
    bird, body : str
    start_frame, end_frame : int, file frame numbers (inclusive).
    labels_before : list of str, labels in body order.
    labels_after : list of str, which recorded label now fills each slot.
    error_before_mm, error_after_mm : float, worst distance misfit in the stretch.
    """
    bird: str
    body: str
    start_frame: int
    end_frame: int
    labels_before: list
    labels_after: list
    error_before_mm: float
    error_after_mm: float

    def as_dict(self) -> dict:
        """JSON-ready."""
        return dict(vars(self))


def _pairs(m: int):
    return np.triu_indices(m, 1)


def distance_jumps(points, jump_mm: float = 10.0) -> np.ndarray:
    """(T,) bool: frames where some inter-marker distance changed by more than ``jump_mm`` since the previous frame.

    Parameters
    ----------
    points : (T, M, 3) float64 mm, NaN = missing.
    """
    i, j = _pairs(points.shape[1])
    d = np.linalg.norm(points[:, i] - points[:, j], axis=-1)
    with np.errstate(invalid="ignore"):
        jump = np.nanmax(np.abs(np.diff(d, axis=0)), axis=1, initial=0.0) > jump_mm
    return np.concatenate([[False], jump])


def best_labelling(points, template, tol_mm: float = 6.0, margin_mm: float = 4.0, sep_mm: float = 1.5):
    """The labelling of each frame that best fits the template's distances.

    Parameters
    ----------
    points : (T, M, 3) float64 one body's markers, mm, NaN = missing.
    template : (M, 3) float64 body-frame markers, mm.
    tol_mm : float, largest misfit of an accepted labelling.
    margin_mm : float, how much better than the recorded labelling it must be.
    sep_mm : float, how much better than any other distinct labelling it must be.

    Returns
    -------
    perm : (T, M) int64, slot j takes recorded marker ``perm[t, j]`` (identity = unchanged).
    err_before, err_after : (T,) float64 worst distance misfit, mm (NaN if < 2 pairs seen).
    ambiguous : (T,) bool, a swap is likely but several labellings fit.
    """
    m = points.shape[1]
    perms = np.array(list(itertools.permutations(range(m))))           # (P, M), identity first
    i, j = _pairs(m)
    dt = np.linalg.norm(template[i] - template[j], axis=-1)             # (Q,)
    q = points[:, perms]                                                # (T, P, M, 3)
    d = np.linalg.norm(q[:, :, i] - q[:, :, j], axis=-1)                # (T, P, Q)
    mis = np.abs(d - dt)
    n_seen = np.isfinite(mis).sum(-1)
    with np.errstate(invalid="ignore"):
        err = np.where(n_seen >= 2, np.nanmax(np.where(np.isfinite(mis), mis, -np.inf), axis=-1), np.nan)
    before = err[:, 0]
    e = np.where(np.isfinite(err), err, np.inf)
    best = np.argmin(e, axis=1)
    e_best = e[np.arange(len(e)), best]
    swap = (e_best <= tol_mm) & (before > e_best + margin_mm)
    rivals = ((e <= e_best[:, None] + sep_mm) & _differs(perms, best, q)).any(1)
    ambiguous = swap & rivals
    use = swap & ~rivals
    chosen = np.where(use, best, 0)
    return perms[chosen], before, np.where(use, e_best, before), ambiguous


def _differs(perms, best, q):
    """(T, P) bool: permutation p places the seen markers differently from the best one."""
    seen = np.isfinite(q[:, 0, :, 0])                      # (T, M) recorded marker seen
    pb = perms[best]                                       # (T, M)
    moved = perms[None] != pb[:, None]                     # (T, P, M)
    matters = seen[:, perms] | np.take_along_axis(seen, pb, 1)[:, None]
    return (moved & matters).any(-1)


def repair_body(points, template, tol_mm: float = 6.0, margin_mm: float = 4.0):
    """Relabel one body's markers; returns (repaired (T, M, 3), perm (T, M), before (T,), after (T,), ambiguous (T,))."""
    perm, before, after, amb = best_labelling(points, template, tol_mm, margin_mm)
    fixed = np.take_along_axis(points, perm[:, :, None], axis=1)
    return fixed, perm, before, after, amb


def _events(perm, before, after, frames, bird, body, labels):
    ident = np.arange(perm.shape[1])
    changed = (perm != ident).any(1)
    out = []
    start = None
    for t in range(len(changed) + 1):
        boundary = t == len(changed) or not changed[t] or (start is not None and (perm[t] != perm[start]).any())
        if start is not None and boundary:
            sl = slice(start, t)
            out.append(SwapEvent(bird, body, int(frames[start]), int(frames[t - 1]), list(labels),
                                 [labels[k] for k in perm[start]], float(np.nanmax(before[sl])),
                                 float(np.nanmax(after[sl]))))
            start = None
        if t < len(changed) and changed[t] and start is None:
            start = t
    return out


def repair_swaps(mocap: MocapData, assignment, templates=None, tol_mm: float = 6.0,
                 margin_mm: float = 4.0, window: int = 100):
    """Find and undo label swaps in every body of every bird.

    Parameters
    ----------
    mocap : MocapData
    assignment : MarkerAssignment
    templates : dict bird -> {marker: (3,)}, optional
        Built from the calmest stretch of the data when not given.

    Returns
    -------
    repaired : MocapData (same labels and columns)
    events : list of SwapEvent
    stats : dict with frames changed and ambiguous frames per bird/body
    """
    templates = templates or build_templates(mocap, assignment, window)
    pts = mocap.points.copy()
    events, stats = [], {}
    for bird in assignment.birds:
        for body in dict.fromkeys(assignment.marker_body):
            cols = assignment.columns(bird, body)
            names = [mk for mk, bb in zip(assignment.markers, assignment.marker_body) if bb == body]
            tmpl = templates.get(bird, {})
            if (cols < 0).any() or not all(n in tmpl for n in names):
                continue
            fixed, perm, before, after, amb = repair_body(pts[:, cols], np.array([tmpl[n] for n in names]),
                                                          tol_mm, margin_mm)
            pts[:, cols] = fixed
            labels = [mocap.labels[c] for c in cols]
            events += _events(perm, before, after, mocap.frames, bird, body, labels)
            stats[f"{bird}/{body}"] = {"frames_changed": int((perm != np.arange(len(cols))).any(1).sum()),
                                       "ambiguous_frames": int(amb.sum())}
    out = MocapData(list(mocap.labels), pts, mocap.frames.copy(), mocap.rate, mocap.source, dict(mocap.extra))
    return out, events, stats


def write_swap_report(path: str | Path, events) -> None:
    """CSV report: one row per swap event."""
    with atomic_write(path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["bird", "body", "start_frame", "end_frame", "labels_before", "labels_after",
                    "error_before_mm", "error_after_mm"])
        for e in events:
            w.writerow([e.bird, e.body, e.start_frame, e.end_frame, " ".join(e.labels_before),
                        " ".join(e.labels_after), f"{e.error_before_mm:.2f}", f"{e.error_after_mm:.2f}"])
