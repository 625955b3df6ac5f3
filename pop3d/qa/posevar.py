"""Pose variation (paper supplement): orientation of the head and body planes.

Head plane: beak (origin), left eye, right eye. Body plane: tail (origin),
left shoulder, right shoulder. The plane normal is
``n = normalize((pt1 - origin) x (pt2 - origin))`` (right-hand rule with the
species' left point first). Angles are those between n and the world x, y and z
axes (``arccos(n . e)``, radians in code, degrees in reports); the reference
script stored the direction cosines themselves, with the x/z labels swapped.
The number of unique orientations counts distinct (x, y, z) angle triples
after binning to ``bin_deg`` (1 degree by default).

Other body plans (:func:`default_planes`): one plane per rigid body with three
keypoints: its first left/right pair (left first) with the body's first other
keypoint as origin, else its first three keypoints; the plane is named after the body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pop3d.errors import Pop3dError

__all__ = ["PLANES", "PlaneVariation", "plane_normals", "pose_variation", "default_planes"]

#: plane name -> (origin, pt1, pt2) keypoint names (pigeon body plan)
PLANES = {
    "head": ("hd_beak", "hd_leftEye", "hd_rightEye"),
    "body": ("bp_tail", "bp_leftShoulder", "bp_rightShoulder"),
}


def default_planes(species) -> dict:
    """Plane name -> (origin, pt1, pt2) for ``species``: :data:`PLANES` for the pigeon's points, else per body."""
    names = set(species.point_names)
    if all(n in names for plane in PLANES.values() for n in plane):
        return dict(PLANES)
    out = {}
    for body in species.bodies:
        kps = [k.name for k in species.keypoints if k.body == body.prefix]
        if len(kps) < 3:
            continue
        pair = next(((a, b) for a, b in species.flip_pairs if a in kps and b in kps), None)
        if pair is not None:
            origin = next(k for k in kps if k not in pair)
            out[body.name] = (origin, *pair)
        else:
            out[body.name] = tuple(kps[:3])
    return out


@dataclass(frozen=True)
class PlaneVariation:
    """Orientation statistics of one plane.

    Attributes
    ----------
    name : str
    normals : (F, B, 3) float64, unit, NaN = missing
    angles : (F, B, 3) float64, radians, angle of the normal to world x, y, z
    histograms : (3, n_bins) int64, counts per bin of each angle
    bin_edges_deg : (n_bins + 1,) float64, degrees
    unique_orientations : int
    n_valid : int, (frame, bird) pairs with a normal
    """

    name: str
    normals: np.ndarray
    angles: np.ndarray
    histograms: np.ndarray
    bin_edges_deg: np.ndarray
    unique_orientations: int
    n_valid: int

    def summary(self) -> dict:
        """JSON-friendly summary (degrees)."""
        deg = np.degrees(self.angles.reshape(-1, 3))
        deg = deg[np.isfinite(deg).all(-1)]
        out = {"n_valid": self.n_valid, "unique_orientations": self.unique_orientations}
        for k, axis in enumerate("xyz"):
            col = deg[:, k]
            out[f"angle_{axis}_deg"] = {
                "mean": float(col.mean()) if col.size else None,
                "std": float(col.std()) if col.size else None,
                "min": float(col.min()) if col.size else None,
                "max": float(col.max()) if col.size else None}
        return out


def plane_normals(points, species, origin: str, pt1: str, pt2: str) -> np.ndarray:
    """Unit normals of the plane through three keypoints.

    Parameters
    ----------
    points : (F, B, P, 3) float64, world mm, NaN = missing
    species : pop3d.species.Species
    origin, pt1, pt2 : str, point names

    Returns
    -------
    (F, B, 3) float64, unit vectors, NaN where a point is missing or they are collinear
    """
    try:
        o, a, b = (species.point_index(n) for n in (origin, pt1, pt2))
    except (KeyError, ValueError) as exc:
        raise Pop3dError(f"pose variation: the species has no point {exc}") from None
    pts = np.asarray(points, dtype=np.float64)
    n = np.cross(pts[:, :, a] - pts[:, :, o], pts[:, :, b] - pts[:, :, o])
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 1e-9, n / norm, np.nan)


def pose_variation(points, species, planes=None, bin_deg: float = 1.0) -> dict:
    """Plane orientations, histograms and unique-orientation counts.

    Parameters
    ----------
    points : (F, B, P, 3) float64, world mm, NaN = missing
    species : pop3d.species.Species
    planes : dict name -> (origin, pt1, pt2), optional (default :func:`default_planes`)
    bin_deg : float, bin width in degrees for histograms and unique orientations

    Returns
    -------
    dict name -> PlaneVariation
    """
    planes = default_planes(species) if planes is None else planes
    edges = np.arange(0.0, 180.0 + bin_deg, bin_deg)
    out = {}
    for name, (o, a, b) in planes.items():
        n = plane_normals(points, species, o, a, b)
        ang = np.arccos(np.clip(n, -1.0, 1.0))                   # angle to each world axis
        flat = np.degrees(ang.reshape(-1, 3))
        flat = flat[np.isfinite(flat).all(-1)]
        hist = np.stack([np.histogram(flat[:, k], edges)[0] for k in range(3)])
        unique = _unique_rows(np.floor(flat / bin_deg).astype(np.int64))
        out[name] = PlaneVariation(name, n, ang, hist, edges, unique, int(flat.shape[0]))
    return out


def _unique_rows(bins: np.ndarray) -> int:
    """Number of distinct rows of an (N, 3) int64 array (``np.unique(axis=0)``, by one int64 key per row)."""
    if not bins.size:
        return 0
    b = bins - bins.min(0)
    span = b.max(0) + 1
    key = (b[:, 0] * span[1] + b[:, 1]) * span[2] + b[:, 2]
    return int(np.unique(key).size)
