"""Marker-to-bird/body assignment and marker templates (``<bird>.mp``).

Labels are matched to the species' markers by name: a label is split into a
subject and a marker name at ``:`` (Vicon ``Subject:Marker``) or at the last
``_`` (``452_0107_bp1``); the subject loses a trailing ``_<body prefix>``
(Vicon objects named ``452_0107_hd``). A mapping file overrides names
(:func:`read_mapping`): a CSV ``label,bird,marker``, ``label,body,marker`` (a new
species' labels mapped to the plan's bodies and markers, the bird from the label's
subject) or ``label,bird,body,marker``.

A template is built from a *calm stretch*: the window of frames where all the
body's markers are seen and the distances between them vary least. The
markers are aligned over the window (Kabsch), averaged, centred on their
centroid and kept in the world orientation of the window's first frame (as
Vicon does when an object is created).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pop3d.errors import FormatError, Pop3dError
from pop3d.mocap import MocapData
from pop3d.pipeline.kabsch import kabsch
from pop3d.species import default_species

__all__ = ["MarkerAssignment", "assign_markers", "read_mapping", "to_raw_tracking",
           "calm_window", "build_template", "build_template_for", "build_templates"]


@dataclass
class MarkerAssignment:
    """Which mo-cap column holds which bird's marker.

    Attributes
    ----------
    birds : list of str, (B,) in first-seen order.
    markers : list of str, (Ms,) species marker names in body order (bp1..bp4, hd1..hd4).
    marker_body : list of str, (Ms,) body prefix of each marker.
    index : (B, Ms) int64 column into the mo-cap labels, -1 = not in the file.
    unassigned : list of str, labels that match no bird marker (e.g. the sync object).
    """
    birds: list[str]
    markers: list[str]
    marker_body: list[str]
    index: np.ndarray
    unassigned: list[str] = field(default_factory=list)

    def columns(self, bird: str, body: str) -> np.ndarray:
        """(M_b,) int64 mo-cap columns of one body of one bird (-1 = missing)."""
        sel = [i for i, b in enumerate(self.marker_body) if b == body]
        return self.index[self.birds.index(bird), sel]

    def summary(self) -> dict:
        """JSON-ready summary: per bird, the missing markers."""
        return {"birds": self.birds, "unassigned": self.unassigned,
                "missing": {b: [m for m, i in zip(self.markers, self.index[k]) if i < 0]
                            for k, b in enumerate(self.birds)}}


def _label_subject(label: str) -> str:
    """The subject of a mo-cap label: before ``:`` (Vicon), else before the last ``_``."""
    return label.rsplit(":", 1)[0] if ":" in label else label.rpartition("_")[0]


def read_mapping(path: str | Path, species=None) -> dict[str, tuple[str, str]]:
    """``label -> (bird, marker)`` from a mapping CSV.

    Headers: ``label,bird,marker``; ``label,body,marker`` (the bird is the
    label's subject: ``Bird7:HeadFront`` -> ``Bird7``); ``label,bird,body,marker``.
    ``body`` is a rigid body of ``species`` (prefix or name) and ``marker`` one of
    its markers; with ``species`` given every marker is checked against the plan.

    Raises
    ------
    FormatError
        Naming the line and column of a bad row (unknown body or marker, label
        mapped twice, no subject in the label).
    """
    path = Path(path)
    try:
        rows = list(csv.reader(path.open(newline="", encoding="utf-8-sig")))
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise FormatError(path, f"not a CSV text file ({exc})") from None
    header = [c.strip().lower() for c in rows[0]] if rows else []
    if header not in (["label", "bird", "marker"], ["label", "body", "marker"], ["label", "bird", "body", "marker"]):
        raise FormatError(path, "the header must be label,bird,marker or label,body,marker or "
                                "label,bird,body,marker", line=1)
    if "body" in header and species is None:
        raise FormatError(path, "a mapping with a body column needs the species (--species)", line=1)
    out: dict[str, tuple[str, str]] = {}
    for i, r in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in r):
            continue
        if len(r) != len(header) or not all(c.strip() for c in r):
            raise FormatError(path, f"expected {len(header)} non-empty fields ({','.join(header)})", line=i)
        row = dict(zip(header, (c.strip() for c in r)))
        out_row = _mapping_row(path, i, row, species)
        if row["label"] in out:
            raise FormatError(path, f"label {row['label']!r} is mapped twice", line=i, column="label")
        out[row["label"]] = out_row
    return out


def _mapping_row(path, line: int, row: dict, species) -> tuple[str, str]:
    """(bird, marker) of one mapping row, checked against the plan."""
    bird = row.get("bird") or _label_subject(row["label"])
    if not bird:
        raise FormatError(path, f"label {row['label']!r} has no subject (Subject:Marker); add a bird column",
                          line=line, column="label")
    if species is None:
        return bird, row["marker"]
    if "body" in row:
        try:
            body = species.bodies[species.body_index(row["body"])]
        except KeyError:
            raise FormatError(path, f"{row['body']!r} is no rigid body of {species.name} "
                                    f"({', '.join(b.prefix for b in species.bodies)})", line=line,
                              column="body") from None
        names = body.markers
    else:
        names = [m for b in species.bodies for m in b.markers]
    if row["marker"] not in names:
        raise FormatError(path, f"{row['marker']!r} is not one of the markers {', '.join(names)}", line=line,
                          column="marker")
    return bird, row["marker"]


def _split(label: str, markers: set[str], prefixes: set[str]):
    if ":" in label:
        subject, name = label.rsplit(":", 1)
    else:
        subject, _, name = label.rpartition("_")
    if name not in markers or not subject:
        return None
    for p in prefixes:
        if subject.endswith("_" + p):
            subject = subject[: -len(p) - 1]
    return subject, name


def assign_markers(labels, species=None, mapping=None) -> MarkerAssignment:
    """Match mo-cap labels to birds and species markers.

    Parameters
    ----------
    labels : sequence of str, (M,) as in the file.
    species : pop3d.species.Species, optional (pigeon by default).
    mapping : dict label -> (bird, marker), optional; overrides name matching.

    Returns
    -------
    MarkerAssignment

    Raises
    ------
    Pop3dError
        No bird found, or one bird marker claimed by two labels.
    """
    if species is None:

        species = default_species()
    markers = [m for b in species.bodies for m in b.markers]
    bodies = [b.prefix for b in species.bodies for _ in b.markers]
    mset, prefixes = set(markers), {b.prefix for b in species.bodies}
    found: dict = {}
    unassigned: list = []
    for col, lab in enumerate(labels):
        hit = (mapping or {}).get(lab) or _split(lab, mset, prefixes)
        if hit is None or hit[1] not in mset:
            unassigned.append(lab)
            continue
        if hit in found:
            raise Pop3dError(f"marker {hit[1]!r} of bird {hit[0]!r} is claimed by both "
                             f"{labels[found[hit]]!r} and {lab!r}")
        found[hit] = col
    birds = list(dict.fromkeys(b for b, _ in found))
    if not birds:
        raise Pop3dError(f"no label matches a {species.name} marker ({', '.join(markers)}); "
                         "give a mapping file (label,bird,marker)")
    index = np.full((len(birds), len(markers)), -1, dtype=np.int64)
    for (bird, mk), col in found.items():
        index[birds.index(bird), markers.index(mk)] = col
    return MarkerAssignment(birds, markers, bodies, index, unassigned)


def to_raw_tracking(mocap: MocapData, assignment: MarkerAssignment, keep_unassigned: bool = False) -> MocapData:
    """Reorder to the dataset's ``Raw3DTrackingData.csv`` naming: ``<bird>_<marker>`` per bird, body order.

    With ``keep_unassigned`` the labels that are no bird's marker (the LED sync
    object) follow, named ``Subject_Marker`` (``:`` -> ``_``), so that the written
    file can be synchronised again (``pop3d sync ... --sync-object Subject``).
    """
    labels, cols = [], []
    for b, bird in enumerate(assignment.birds):
        for m, mk in enumerate(assignment.markers):
            labels.append(f"{bird}_{mk}")
            cols.append(assignment.index[b, m])
    if keep_unassigned:
        for lab in assignment.unassigned:
            name = lab.replace(":", "_")
            if name in labels:
                raise Pop3dError(f"mo-cap label {lab!r} would be written as {name!r}, which is taken")
            labels.append(name)
            cols.append(mocap.labels.index(lab))
    cols = np.asarray(cols, dtype=np.int64)
    pts = np.where((cols >= 0)[None, :, None], mocap.points[:, np.maximum(cols, 0)], np.nan)
    return MocapData(labels, pts, mocap.frames.copy(), mocap.rate, mocap.source)


def _pair_distances(points) -> np.ndarray:
    """(T, M, 3) -> (T, M*(M-1)/2) distances between markers, mm."""
    i, j = np.triu_indices(points.shape[1], 1)
    return np.linalg.norm(points[:, i] - points[:, j], axis=-1)


def calm_window(points, window: int = 100) -> int:
    """Row where the calmest ``window`` frames begin.

    Parameters
    ----------
    points : (T, M, 3) float64 one body's markers, mm, NaN = missing.

    Returns
    -------
    int row index; raises Pop3dError if no window has all markers in every frame.
    """
    t = points.shape[0]
    if t < window:
        raise Pop3dError(f"only {t} frames; a calm stretch needs {window}")
    d = _pair_distances(points)
    full = np.isfinite(d).all(1)
    if not full.any():
        raise Pop3dError("the markers are never all seen together")
    x = np.where(full[:, None], d - np.median(d[full], axis=0), 0.0)  # centred: no cancellation

    def window_sum(a):
        c = np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)])
        return c[window:] - c[:-window]

    n_ok = window_sum(full.astype(np.float64))
    var = window_sum(x ** 2) / window - (window_sum(x) / window) ** 2
    score = np.where(n_ok == window, var.sum(1), np.inf)
    if not np.isfinite(score).any():
        raise Pop3dError(f"no stretch of {window} frames with all markers seen; use a shorter --calm-window")
    return int(np.argmin(score))


def build_template(points, window: int = 100) -> np.ndarray:
    """A marker template from the calmest stretch.

    Parameters
    ----------
    points : (T, M, 3) float64 one body's markers, world mm, NaN = missing.

    Returns
    -------
    (M, 3) float64 body-frame positions, mm (centroid at the origin).
    """
    s = calm_window(points, window)
    seg = points[s:s + window]
    ref = seg[0] - seg[0].mean(0)
    for _ in range(2):
        fit = kabsch(ref, seg)
        back = np.einsum("tji,tmj->tmi", fit.R, seg - fit.t[:, None])  # R^T (x - t)
        ref = back.mean(0)
        ref -= ref.mean(0)
    return ref


def build_template_for(mocap: MocapData, assignment: MarkerAssignment, bird: str, window: int = 100) -> dict:
    """One bird's template ``{marker: (3,) mm}`` from each body's calmest stretch (bodies with a missing
    marker left out); raises Pop3dError if a body's markers are never all seen for ``window`` frames."""
    tmpl: dict = {}
    for body in dict.fromkeys(assignment.marker_body):
        cols = assignment.columns(bird, body)
        if (cols < 0).any():
            continue
        names = [m for m, bb in zip(assignment.markers, assignment.marker_body) if bb == body]
        try:
            tmpl.update(zip(names, build_template(mocap.points[:, cols], window)))
        except Pop3dError as exc:
            raise Pop3dError(f"template of {bird} {body}: {exc}") from None
    return tmpl


def build_templates(mocap: MocapData, assignment: MarkerAssignment, window: int = 100):
    """Templates of every bird: ``{bird: {marker: (3,) mm}}`` (bodies with a missing marker are skipped)."""
    return {bird: build_template_for(mocap, assignment, bird, window) for bird in assignment.birds}
