"""The birds as ellipsoids: one description for rendering and for true visibility.

Each bird is a set of ellipsoids attached to its rigid bodies (trunk, tail,
backpack, legs, head, beak, cere, eyes, marker balls) plus a neck between trunk
and head and a flat shadow on the floor. A point is *visible* in a camera when it
projects into the image and no ellipsoid (of any bird, its own included) lies in
front of it along the viewing ray by more than ``VIS_TOL_MM`` (a marker is the
centre of its 4 mm ball, keypoints lie on the surfaces).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .annotate import project_cv
from .birds import EXTRA, HEAD, TRUNK

__all__ = ["Primitives", "bird_primitives", "neck_lengths", "visibility", "session_visibility", "MARKER_RADIUS", "VIS_TOL_MM",
           "OPAQUE", "MARKER", "PROBE", "SHADOW"]

MARKER_RADIUS = 4.0  #: mm (8 mm retro-reflective balls)
VIS_TOL_MM = 5.0
OPAQUE, MARKER, PROBE, SHADOW = 0, 1, 2, 3

# (role, centre, semi-axes, BGR colour, kind) in body frames at scale 1, mm:
# trunk, folded wings, tail, backpack, legs; head, beak, cere; a generic body.
_PARTS = [
    (TRUNK, (10, 0, -55), (70, 48, 50), (146, 141, 136), OPAQUE),
    (TRUNK, (-20, 32, -58), (55, 17, 28), (118, 116, 114), OPAQUE),
    (TRUNK, (-20, -32, -58), (55, 17, 28), (118, 116, 114), OPAQUE),
    (TRUNK, (-58, 0, -34), (32, 24, 6), (95, 92, 88), OPAQUE),
    (TRUNK, (0, 0, -2), (24, 17, 6), (35, 35, 38), OPAQUE),
    (TRUNK, (18, 14, -138), (5, 5, 34), (90, 90, 190), OPAQUE),
    (TRUNK, (18, -14, -138), (5, 5, 34), (90, 90, 190), OPAQUE),
    (HEAD, (0, 0, 0), (18, 10.5, 14), (125, 118, 112), OPAQUE),
    (HEAD, (26, 0, 0), (10.5, 3.2, 3.2), (70, 75, 85), OPAQUE),
    (HEAD, (18, 0, 3.5), (3.5, 3, 2), (225, 230, 232), OPAQUE),
    (EXTRA, (0, 0, 0), (20, 20, 20), (130, 130, 130), OPAQUE),
]
_EYE_RADIUS = 2.6
_NECK_COLOUR = (105, 128, 92)


@dataclass
class Primitives:
    """Ellipsoids of all birds at N time samples.

    Attributes
    ----------
    center : (N, E, 3) float64, world mm.
    rot : (N, E, 3, 3) float64, world-from-ellipsoid rotation.
    axes : (E, 3) float64, semi-axes, mm.
    color : (E, 3) float64, BGR 0-255.
    kind : (E,) int, OPAQUE / MARKER / PROBE / SHADOW.
    bird : (E,) int, owning bird.
    """

    center: np.ndarray
    rot: np.ndarray
    axes: np.ndarray
    color: np.ndarray
    kind: np.ndarray
    bird: np.ndarray

    def select(self, n) -> "Primitives":
        """The primitives at time samples ``n`` (an index or slice)."""
        return Primitives(self.center[n], self.rot[n], self.axes, self.color, self.kind, self.bird)


def _frame_from_axis(u: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations whose first column is the unit vector u."""
    a = np.where(np.abs(u[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    v = np.cross(u, a)
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    w = np.cross(u, v)
    return np.stack([u, v, w], axis=-1)


def _static_parts(species, template, roles, probe: bool):
    """Per body: list of (centre, axes, colour, kind) in that body's frame."""
    s, out = template.scale, []
    tint = np.array([1.0 + 0.08 * template.hue, 1.0, 1.0 - 0.08 * template.hue])
    for k, body in enumerate(species.bodies):
        parts = [(np.array(c, float) * s, np.array(a, float) * s, np.array(col, float) * tint, kind)
                 for role, c, a, col, kind in _PARTS if role == roles[k]]
        nm = len(body.markers)
        pts = template.body_points[k]
        for m in pts[:nm]:
            parts.append((m, np.full(3, MARKER_RADIUS), np.array([235.0, 235.0, 235.0]), MARKER))
        names = [kp.name for kp in species.keypoints if kp.body == body.prefix]
        for name, p in zip(names, pts[nm:]):
            if name.endswith("Eye"):
                parts.append((p, np.full(3, _EYE_RADIUS), np.array([20.0, 110.0, 235.0]), OPAQUE))
            if probe and name.endswith("beak"):
                parts.append((p, np.full(3, 3.0), np.array([255.0, 0.0, 255.0]), PROBE))
        out.append(parts)
    return out


def _neck(R, t, b, s, k_trunk, k_head):
    """Neck base and top of bird ``b`` (scale ``s``) at N times, (N, 3) world mm each."""
    base = np.einsum("nij,j->ni", R[:, b, k_trunk], np.array([50.0, 0, -18]) * s) + t[:, b, k_trunk]
    top = np.einsum("nij,j->ni", R[:, b, k_head], np.array([-10.0, 0, -8]) * s) + t[:, b, k_head]
    return base, top


def neck_lengths(templates, roles, poses) -> np.ndarray | None:
    """(B,) mean neck length of each bird over all N times, mm (None without a head).

    The neck's long semi-axis depends on it: pass it to :func:`bird_primitives` of a
    block of times to get the ellipsoids of those times as the whole series has them.
    """
    if HEAD not in roles:
        return None
    R, t = poses
    k_trunk, k_head = roles.index(TRUNK), roles.index(HEAD)
    out = []
    for b, tp in enumerate(templates):
        base, top = _neck(R, t, b, tp.scale, k_trunk, k_head)
        out.append(np.mean(np.linalg.norm(top - base, axis=-1)))
    return np.array(out)


def bird_primitives(species, templates, roles, poses, probe: bool = False, neck=None) -> Primitives:
    """Ellipsoids of every bird at N times.

    Parameters
    ----------
    species : Species
    templates : list of BirdTemplate, (B,)
    roles : list of str, (NB,)
    poses : (R (N, B, NB, 3, 3), t (N, B, NB, 3))
    probe : bool
        Add a magenta 3 mm ball drawn on top at each beak keypoint (tests only).
    neck : (B,) float, optional
        Mean neck lengths, mm (:func:`neck_lengths` of a longer series of which ``poses``
        is a block); default the mean over these N times.
    """
    R, t = poses
    N = t.shape[0]
    centers, rots, axes, colors, kinds, birds = [], [], [], [], [], []
    k_trunk = roles.index(TRUNK)
    k_head = roles.index(HEAD) if HEAD in roles else None
    for b, tp in enumerate(templates):
        for k, parts in enumerate(_static_parts(species, tp, roles, probe)):
            for c, a, col, kind in parts:
                centers.append(np.einsum("nij,j->ni", R[:, b, k], c) + t[:, b, k])
                rots.append(R[:, b, k])
                axes.append(a), colors.append(col), kinds.append(kind), birds.append(b)
        s = tp.scale
        if k_head is not None:
            base, top = _neck(R, t, b, s, k_trunk, k_head)
            seg = top - base
            length = np.linalg.norm(seg, axis=-1)
            centers.append(0.5 * (base + top))
            rots.append(_frame_from_axis(seg / length[:, None]))
            mean = np.mean(length) if neck is None else neck[b]
            axes.append(np.array([mean / 2 + 10 * s, 16 * s, 16 * s]))
            colors.append(np.array(_NECK_COLOUR, float)), kinds.append(OPAQUE), birds.append(b)
        yaw = np.arctan2(R[:, b, k_trunk, 1, 0], R[:, b, k_trunk, 0, 0])
        c, sn, z = np.cos(yaw), np.sin(yaw), np.zeros(N)
        rz = np.stack([np.stack([c, -sn, z], -1), np.stack([sn, c, z], -1),
                       np.stack([z, z, z + 1], -1)], -2)
        centers.append(np.concatenate([t[:, b, k_trunk, :2], np.full((N, 1), 0.5)], axis=1))
        rots.append(rz), axes.append(np.array([85.0, 55.0, 0.4]) * [s, s, 1])
        colors.append(np.zeros(3)), kinds.append(SHADOW), birds.append(b)
    return Primitives(np.stack(centers, 1), np.stack(rots, 1), np.array(axes), np.array(colors),
                      np.array(kinds), np.array(birds))


def quadrics(prims: Primitives, Rc, tc) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoids in a camera frame: A (N, E, 3, 3) and centres (N, E, 3).

    ``(x - c)^T A (x - c) = 1`` is the surface, in camera mm.
    """
    Q = np.einsum("ij,nejk->neik", Rc, prims.rot)
    A = np.einsum("neij,ej,nekj->neik", Q, 1.0 / prims.axes**2, Q)
    c = prims.center @ Rc.T + tc
    return A, c


def session_visibility(species, templates, roles, poses, cams, points, block: int = 1800) -> np.ndarray:
    """(C, N, B, P) bool: :func:`visibility` in every camera, without every time's ellipsoids at once.

    The ellipsoids are made ``block`` times at a time (all of them: ~0.8 GB at 20 min x 10
    birds); each time's visibility depends on that time only, so the result is the same.

    Parameters
    ----------
    poses : (R (N, B, NB, 3, 3), t (N, B, NB, 3)); points : (N, B, P, 3) float, world mm (true).
    """
    R, t = poses
    N = t.shape[0]
    neck = neck_lengths(templates, roles, poses)
    out = np.empty((len(cams),) + points.shape[:3], bool)
    for s in range(0, N, block):
        sl = slice(s, min(N, s + block))
        prims = bird_primitives(species, templates, roles, (R[sl], t[sl]), neck=neck)
        for c, cam in enumerate(cams):
            out[c, sl] = visibility(prims, cam, points[sl])
    return out


def visibility(prims: Primitives, cam, points, chunk: int = 60) -> np.ndarray:
    """True visibility of points in one camera.

    Parameters
    ----------
    prims : Primitives at the same N times as ``points``.
    cam : Camera
    points : (N, B, P, 3) float, world mm (true).

    Returns
    -------
    (N, B, P) bool: in the image ([0, W] x [0, H]), in front of the camera, and
    not hidden by any bird's ellipsoid.
    """
    N, B, P = points.shape[:3]
    keep = np.isin(prims.kind, (OPAQUE, MARKER))
    reach = prims.axes[keep].max(-1)
    out = np.zeros((N, B, P), bool)
    for n0 in range(0, N, chunk):
        sl = slice(n0, min(n0 + chunk, N))
        A, c = quadrics(prims.select(sl), cam.R, cam.tvec)
        A, c = A[:, keep], c[:, keep]
        pc = cam.to_camera(points[sl]).reshape(sl.stop - sl.start, B * P, 3)
        z = pc[..., 2]
        d = pc / z[..., None]
        cz = np.maximum(c[..., 2], 1.0)
        # cull: ellipsoids whose bounding sphere cannot cover the ray, or lie behind the point
        du = d[:, :, None, :2] - (c[..., :2] / cz[..., None])[:, None]
        rad = 1.2 * reach / cz
        cand = (np.sum(du * du, axis=-1) < (rad * rad)[:, None]) \
            & ((cz - reach)[:, None, :] < (z - VIS_TOL_MM)[..., None])
        ni, ri, ei = np.nonzero(cand)
        dd, Ae, ce = d[ni, ri], A[ni, ei], c[ni, ei]
        Ad = (Ae @ dd[:, :, None])[..., 0]
        a = np.sum(Ad * dd, -1)
        b = np.sum(Ad * ce, -1)
        cc = np.sum((Ae @ ce[:, :, None])[..., 0] * ce, -1) - 1.0
        disc = b * b - a * cc
        with np.errstate(invalid="ignore"):
            depth = (b - np.sqrt(disc)) / a
        occl = (disc >= 0) & (depth > 1.0) & (depth < z[ni, ri] - VIS_TOL_MM)
        hidden = np.zeros(z.shape, bool)
        hidden[ni[occl], ri[occl]] = True
        px = project_cv(cam, points[sl], float32=False)  # per block: the whole session's 2D is GBs at 20 min
        with np.errstate(invalid="ignore"):
            inside = (px[..., 0] >= 0) & (px[..., 1] >= 0) & (px[..., 0] <= cam.size[0]) \
                & (px[..., 1] <= cam.size[1])
        out[sl] = (~hidden & (z > 1.0)).reshape(-1, B, P) & inside
    return out
