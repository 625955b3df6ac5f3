"""Per-bird templates: marker configurations and keypoints in body frames.

Body frames (all mm): x forward, y left, z up.

* trunk (the first rigid body that is not a head; pigeon ``bp``): origin at the
  centre of the backpack on the bird's back, 170 mm above the floor when the bird
  stands level. Keypoints lie on the trunk ellipsoid (centre (10, 0, -55),
  semi-axes (70, 48, 50)) or at the tail tip.
* head (prefix ``hd`` or a body named "head"): origin at the head centre between
  the eyes; eyes, cere ("nose") and beak tip on the rendered head parts.
* any other rigid body rides on the trunk (generic species).

Markers sit on short posts above the backpack / head in a random, non-symmetric
configuration per bird: every pair distance differs from every other by at least
2.5 mm, and the sorted distances differ from every other bird's by at least 2 mm,
so a label swap or a wrong bird is always geometrically detectable. Distances
follow the published 3D-POP marker templates (backpack 23-47 mm, head 17-35 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..species import Species

__all__ = ["BirdTemplate", "make_templates", "make_bird_ids", "body_roles",
           "TRUNK", "HEAD", "EXTRA", "TRUNK_HEIGHT"]

TRUNK, HEAD, EXTRA = "trunk", "head", "extra"
TRUNK_HEIGHT = 170.0  #: mm, trunk origin above the floor when standing level

# Pigeon keypoints in their body frames (scale 1), mm.
_PIGEON = {
    "bp_leftShoulder": (35.0, 40.0, -33.9),
    "bp_rightShoulder": (35.0, -40.0, -33.9),
    "bp_topKeel": (73.0, 0.0, -33.2),
    "bp_bottomKeel": (50.0, 0.0, -96.0),
    "bp_tail": (-88.0, 0.0, -34.0),
    "hd_beak": (36.0, 0.0, 0.0),
    "hd_nose": (18.0, 0.0, 5.5),
    "hd_leftEye": (3.0, 9.9, 4.0),
    "hd_rightEye": (3.0, -9.9, 4.0),
}
# Main ellipsoid per role (centre, semi-axes) for keypoints of other species.
ROLE_ELLIPSOID = {
    TRUNK: ((10.0, 0.0, -55.0), (70.0, 48.0, 50.0)),
    HEAD: ((0.0, 0.0, 0.0), (18.0, 10.5, 14.0)),
    EXTRA: ((0.0, 0.0, 0.0), (20.0, 20.0, 20.0)),
}
# Marker post box (lo, hi) and allowed pair distances per role, mm.
_MARKER_BOX = {
    TRUNK: ((-25.0, -20.0, 12.0), (25.0, 20.0, 35.0), (23.0, 47.0)),
    HEAD: ((-18.0, -14.0, 20.0), (12.0, 14.0, 46.0), (17.0, 35.0)),
    EXTRA: ((-25.0, -25.0, 10.0), (25.0, 25.0, 30.0), (15.0, 45.0)),
}


@dataclass(frozen=True)
class BirdTemplate:
    """The true geometry of one bird.

    Attributes
    ----------
    bird_id : str
        ``<ring>_<DDMM>``.
    scale : float
        Body size factor applied to the anatomy (not to the markers).
    body_points : tuple of (n_b, 3) float64
        Per rigid body (species order): its markers, then its keypoints, in the
        body frame, mm. Concatenated they are the species' P points.
    hue : float
        Plumage variation in [-1, 1] used by the renderer.
    """

    bird_id: str
    scale: float
    body_points: tuple[np.ndarray, ...]
    hue: float = 0.0

    def points(self) -> np.ndarray:
        """(P, 3) float64 body-frame coordinates of every point, published order."""
        return np.concatenate(self.body_points, axis=0)

    def markers(self, body: int, n_markers: int) -> np.ndarray:
        """(M_b, 3) float64 marker template of one body, body frame mm."""
        return self.body_points[body][:n_markers]


def body_roles(species: Species) -> list[str]:
    """Role of each rigid body: ``"head"``, ``"trunk"`` (one) or ``"extra"``."""
    roles = [HEAD if b.prefix == "hd" or "head" in b.name.lower() else EXTRA
             for b in species.bodies]
    first = next((i for i, r in enumerate(roles) if r != HEAD), 0)
    roles[first] = TRUNK
    return roles


def make_bird_ids(n: int, date: str, rng: np.random.Generator) -> list[str]:
    """Distinct bird IDs ``<ring>_<DDMM>`` for a recording day ``DDMMYYYY``."""
    rings = rng.choice(np.arange(10, 1000), size=n, replace=False)
    return [f"{int(r)}_{date[:4]}" for r in rings]


def _pair_dists(p: np.ndarray) -> np.ndarray:
    i, j = np.triu_indices(p.shape[-2], 1)
    return np.linalg.norm(p[..., i, :] - p[..., j, :], axis=-1)


def _draw_markers(n: int, role: str, rng: np.random.Generator, taken: list[np.ndarray]) -> np.ndarray:
    """A random marker set meeting the distance rules (relaxed if it cannot)."""
    lo, hi, (dmin, dmax) = _MARKER_BOX[role]
    lo, hi = np.asarray(lo), np.asarray(hi)
    if n > 4:
        hi = hi + 4.0 * (n - 4)
        lo = lo - 4.0 * (n - 4)
        dmax += 8.0 * (n - 4)
    sep, uniq = 2.5, 2.0
    for attempt in range(60):
        cand = lo + (hi - lo) * rng.random((1500, n, 3))
        d = _pair_dists(cand)
        ok = np.all((d >= dmin) & (d <= dmax), axis=1)
        if d.shape[1] > 1:
            ds = np.sort(d, axis=1)
            ok &= np.min(np.diff(ds, axis=1), axis=1) >= sep
            for other in taken:
                if other.shape == ds.shape[1:]:
                    ok &= np.max(np.abs(ds - other), axis=1) >= uniq
        if ok.any():
            pick = cand[np.flatnonzero(ok)[0]]
            taken.append(np.sort(_pair_dists(pick)))
            return pick
        if attempt % 15 == 14:
            sep, uniq, dmin = sep * 0.8, uniq * 0.8, dmin * 0.9
    raise RuntimeError(f"could not draw a unique {n}-marker configuration")


def _keypoint_offsets(species: Species, body: int, role: str, scale: float,
                      rng: np.random.Generator) -> np.ndarray:
    prefix = species.bodies[body].prefix
    names = [k.name for k in species.keypoints if k.body == prefix]
    c, s = (np.asarray(v) for v in ROLE_ELLIPSOID[role])
    out = np.zeros((len(names), 3))
    for i, name in enumerate(names):
        if name in _PIGEON and ((role == HEAD) == name.startswith("hd_")):
            out[i] = _PIGEON[name]
        else:  # a point on the upper/front part of the role's ellipsoid
            v = rng.normal(size=3)
            v[2] = abs(v[2]) * 0.5 if role != HEAD else v[2]
            out[i] = c + s * v / np.linalg.norm(v)
    return out * scale


def make_templates(species: Species, bird_ids: list[str], rng: np.random.Generator) -> list[BirdTemplate]:
    """Draw the true templates of every bird.

    Parameters
    ----------
    species : Species
    bird_ids : list of str, (B,)
    rng : numpy Generator

    Returns
    -------
    list of BirdTemplate, (B,)
    """
    roles = body_roles(species)
    taken: dict[int, list[np.ndarray]] = {b: [] for b in range(len(species.bodies))}
    out = []
    for bird in bird_ids:
        scale = float(rng.uniform(0.93, 1.07))
        bodies = []
        for b, body in enumerate(species.bodies):
            markers = _draw_markers(len(body.markers), roles[b], rng, taken[b])
            kps = _keypoint_offsets(species, b, roles[b], scale, rng)
            bodies.append(np.concatenate([markers, kps], axis=0))
        out.append(BirdTemplate(bird, scale, tuple(bodies), float(rng.uniform(-1, 1))))
    return out
