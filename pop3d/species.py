"""Body plans: rigid bodies, their markers, keypoints, skeleton and left/right pairs.

The body plan is data, not code: a species file (TOML) describes it, and every
part of pop3d (reader, writer, synthesis, pipeline, QA, export, app) takes the
point layout from a :class:`Species`. See ``resources/species/pigeon.toml``.

Point order (P points per bird) is the published 3D-POP CSV order: for each
rigid body in file order, its markers, then the keypoints attached to it.
Keypoint order (K) is the annotation order, i.e. the file order of ``keypoints``.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import tomli_w

from ._paths import resource_path
from .atomic import write_text
from .errors import FormatError, SpeciesError
from .names import check_name

__all__ = ["RigidBody", "Keypoint", "Species", "read_species", "write_species", "default_species",
           "MAX_KEYPOINTS", "MIN_MARKERS"]

#: a plan has at most this many keypoints (K)
MAX_KEYPOINTS = 30
#: a rigid body needs at least this many markers for a 6-DOF pose
MIN_MARKERS = 3

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*$")


@dataclass(frozen=True)
class RigidBody:
    """One rigid body tracked by mo-cap (e.g. the head).

    Attributes
    ----------
    name : str
        Human-readable name ("head").
    prefix : str
        Column prefix used in point names ("hd").
    markers : tuple of str
        Marker point names in template order ("hd1", ..., "hd4"); at least 3.
    """
    name: str
    prefix: str
    markers: tuple[str, ...]


@dataclass(frozen=True)
class Keypoint:
    """An anatomical keypoint rigidly attached to one body.

    Attributes
    ----------
    name : str
        Full point name including the body prefix ("hd_beak").
    body : str
        Prefix of the rigid body it belongs to ("hd").
    color : str
        RGB hex colour for drawing ("#0000ff").
    """
    name: str
    body: str
    color: str = "#ffffff"

    @property
    def rgb(self) -> tuple[int, int, int]:
        """Colour as an (r, g, b) tuple of ints 0-255."""
        h = self.color.lstrip("#")
        return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


@dataclass(frozen=True)
class Species:
    """A body plan.

    Attributes
    ----------
    name : str
    bodies : tuple of RigidBody
        In published column order.
    keypoints : tuple of Keypoint
        In annotation order.
    skeleton : tuple of (str, str)
        Edges between keypoint (or marker) names.
    flip_pairs : tuple of (str, str)
        Left/right pairs, for horizontal-flip augmentation.
    """
    name: str
    bodies: tuple[RigidBody, ...]
    keypoints: tuple[Keypoint, ...]
    skeleton: tuple[tuple[str, str], ...] = ()
    flip_pairs: tuple[tuple[str, str], ...] = ()
    source: str = field(default="", compare=False)

    # ----- derived layout --------------------------------------------------
    @cached_property
    def point_names(self) -> tuple[str, ...]:
        """(P,) point names in published order (markers then keypoints, per body)."""
        names: list[str] = []
        for body in self.bodies:
            names.extend(body.markers)
            names.extend(k.name for k in self.keypoints if k.body == body.prefix)
        return tuple(names)

    @cached_property
    def point_body(self) -> np.ndarray:
        """(P,) int: index into ``bodies`` of each point."""
        out = []
        for bi, body in enumerate(self.bodies):
            n = len(body.markers) + sum(k.body == body.prefix for k in self.keypoints)
            out.extend([bi] * n)
        return np.asarray(out, dtype=np.intp)

    @cached_property
    def point_is_marker(self) -> np.ndarray:
        """(P,) bool: True for markers, False for keypoints."""
        markers = {m for b in self.bodies for m in b.markers}
        return np.array([n in markers for n in self.point_names], dtype=bool)

    @cached_property
    def keypoint_names(self) -> tuple[str, ...]:
        """(K,) keypoint names in annotation order."""
        return tuple(k.name for k in self.keypoints)

    @cached_property
    def keypoint_point_index(self) -> np.ndarray:
        """(K,) int: index into ``point_names`` of each keypoint."""
        pos = {n: i for i, n in enumerate(self.point_names)}
        return np.array([pos[k.name] for k in self.keypoints], dtype=np.intp)

    @cached_property
    def keypoint_body(self) -> np.ndarray:
        """(K,) int: index into ``bodies`` of each keypoint."""
        pos = {b.prefix: i for i, b in enumerate(self.bodies)}
        return np.array([pos[k.body] for k in self.keypoints], dtype=np.intp)

    @property
    def n_points(self) -> int:
        """P, points per bird."""
        return len(self.point_names)

    def body_index(self, prefix: str) -> int:
        """Index of the body with this prefix (or name)."""
        for i, b in enumerate(self.bodies):
            if prefix in (b.prefix, b.name):
                return i
        raise KeyError(f"species {self.name!r} has no rigid body {prefix!r}")

    def body_marker_index(self, body: int | str) -> np.ndarray:
        """(M_b,) int: indices into ``point_names`` of a body's markers, template order."""
        b = self.bodies[body if isinstance(body, int) else self.body_index(body)]
        pos = {n: i for i, n in enumerate(self.point_names)}
        return np.array([pos[m] for m in b.markers], dtype=np.intp)

    def body_point_index(self, body: int | str) -> np.ndarray:
        """Indices into ``point_names`` of all points (markers + keypoints) of a body."""
        bi = body if isinstance(body, int) else self.body_index(body)
        return np.flatnonzero(self.point_body == bi)

    def point_index(self, name: str) -> int:
        """Index of a point name in ``point_names``."""
        try:
            return self.point_names.index(name)
        except ValueError:
            raise KeyError(f"species {self.name!r} has no point {name!r}") from None

    @cached_property
    def skeleton_index(self) -> np.ndarray:
        """(E, 2) int: skeleton edges as indices into ``point_names``."""
        return np.array([[self.point_index(a), self.point_index(b)] for a, b in self.skeleton],
                        dtype=np.intp).reshape(-1, 2)


def _req(table: dict, key: str, kind, path, where: str):
    if key not in table:
        raise SpeciesError(path, f"{where}: missing field {key!r}")
    value = table[key]
    if not isinstance(value, kind):
        raise SpeciesError(path, f"{where}: field {key!r} must be {kind.__name__}, "
                                 f"got {type(value).__name__}")
    return value


def _tables(data: dict, key: str, path, required: bool) -> list[dict]:
    """The array of tables ``key`` (``[[bodies]]``), each entry checked to be a table."""
    value = data.get(key, None if required else [])
    if value is None:
        raise SpeciesError(path, f"top level: missing field {key!r}")
    if not isinstance(value, list):
        raise SpeciesError(path, f"top level: field {key!r} must be an array of tables "
                                 f"([[{key}]]), got {type(value).__name__}")
    for i, t in enumerate(value, 1):
        if not isinstance(t, dict):
            raise SpeciesError(path, f"{key} #{i} must be a table, got {type(t).__name__}")
    return value


def _strings(value, path, where: str, kind: str = "point") -> tuple[str, ...]:
    """A list of names, each checked as a body-part name (it becomes column and file names)."""
    if not isinstance(value, list):
        raise SpeciesError(path, f"{where} must be a list of names, got {type(value).__name__}")
    for v in value:
        if not isinstance(v, str):
            raise SpeciesError(path, f"{where}: {v!r} is not a name (text)")
        _part_name(v, path, where, kind)
    return tuple(value)


def _part_name(name: str, path, where: str, kind: str = "point") -> str:
    try:
        return check_name(name, f"body-part ({kind})", path, column=where)
    except FormatError as exc:
        raise SpeciesError(path, str(exc).split(": ", 1)[1], column=where) from None


def _edges(data: dict, key: str, path) -> tuple[tuple[str, str], ...]:
    value = data.get(key, [])
    if not isinstance(value, list):
        raise SpeciesError(path, f"{key} must be a list of [name, name] pairs")
    for e in value:
        if not (isinstance(e, list) and len(e) == 2 and all(isinstance(n, str) for n in e)):
            raise SpeciesError(path, f"{key}: edge {e!r} is not a pair of point names")
    return tuple(tuple(e) for e in value)


_FIELDS = {"top level": {"name", "bodies", "keypoints", "skeleton", "flip_pairs"},
           "bodies": {"name", "prefix", "markers"}, "keypoints": {"name", "body", "color"}}


def _no_unknown(table: dict, kind: str, path, where: str) -> None:
    extra = sorted(set(table) - _FIELDS[kind])
    if extra:
        raise SpeciesError(path, f"{where}: unknown field {extra[0]!r} (top-level keys such as "
                                 "skeleton must come before the first [[table]])")


def _parse(data: dict, path) -> Species:
    _no_unknown(data, "top level", path, "top level")
    name = _part_name(_req(data, "name", str, path, "top level"), path, "name", "species")
    bodies_raw = _tables(data, "bodies", path, required=True)
    if not bodies_raw:
        raise SpeciesError(path, "at least one [[bodies]] table is required")
    bodies = []
    for i, b in enumerate(bodies_raw, 1):
        where = f"bodies #{i}"
        _no_unknown(b, "bodies", path, where)
        markers = _strings(_req(b, "markers", list, path, where), path, f"{where}.markers", "marker")
        if len(markers) < MIN_MARKERS:
            raise SpeciesError(path, f"{where}: a rigid body needs at least {MIN_MARKERS} markers "
                                     f"for a 6-DOF pose, got {len(markers)}")
        bodies.append(RigidBody(_part_name(_req(b, "name", str, path, where), path, f"{where}.name", "body"),
                                _part_name(_req(b, "prefix", str, path, where), path, f"{where}.prefix",
                                           "body prefix"), markers))
    prefixes = {b.prefix for b in bodies}
    kps = []
    for i, k in enumerate(_tables(data, "keypoints", path, required=False), 1):
        where = f"keypoints #{i}"
        _no_unknown(k, "keypoints", path, where)
        body = _req(k, "body", str, path, where)
        if body not in prefixes:
            raise SpeciesError(path, f"{where}: body {body!r} is not one of {sorted(prefixes)}")
        color = k.get("color", "#ffffff")
        if not (isinstance(color, str) and re.fullmatch(r"#[0-9a-fA-F]{6}", color)):
            raise SpeciesError(path, f"{where}: color {color!r} is not #rrggbb")
        kp_name = _part_name(_req(k, "name", str, path, where), path, f"{where}.name", "keypoint")
        kps.append(Keypoint(kp_name, body, color))
    species = Species(name, tuple(bodies), tuple(kps), _edges(data, "skeleton", path),
                      _edges(data, "flip_pairs", path), str(path))
    _validate(species, path)
    return species


def _validate(sp: Species, path) -> None:
    if len(sp.keypoints) > MAX_KEYPOINTS:
        raise SpeciesError(path, f"keypoints: {len(sp.keypoints)} keypoints, at most {MAX_KEYPOINTS} are supported")
    names = sp.point_names
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise SpeciesError(path, f"duplicate point names: {dup}")
    for n in names:
        if not _NAME.match(n) or n.endswith(("_x", "_y", "_z")):
            raise SpeciesError(path, f"point name {n!r} must be letters/digits/underscores "
                                     "and must not end in _x/_y/_z")
    for field_name, edges in (("skeleton", sp.skeleton), ("flip_pairs", sp.flip_pairs)):
        for e in edges:
            if len(e) != 2 or any(n not in names for n in e):
                raise SpeciesError(path, f"{field_name}: edge {list(e)} names an unknown point")


def read_species(path: str | Path) -> Species:
    """Read a species (body-plan) TOML file.

    Raises
    ------
    SpeciesError
        Naming the file and the field when the file is malformed.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except (FileNotFoundError, IsADirectoryError):
        raise SpeciesError(path, "species file not found") from None
    except UnicodeDecodeError as exc:
        raise SpeciesError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpeciesError(path, f"not valid TOML: {exc}") from None
    except RecursionError:
        raise SpeciesError(path, "not valid TOML: nested too deeply") from None
    return _parse(data, path)


def write_species(species: Species, path: str | Path) -> Path:
    """Write a species file (atomically) that :func:`read_species` reads back."""
    data = {
        "name": species.name,
        "bodies": [{"name": b.name, "prefix": b.prefix, "markers": list(b.markers)}
                   for b in species.bodies],
        "keypoints": [{"name": k.name, "body": k.body, "color": k.color} for k in species.keypoints],
        "skeleton": [list(e) for e in species.skeleton],
        "flip_pairs": [list(e) for e in species.flip_pairs],
    }
    return write_text(path, tomli_w.dumps(data))


def default_species() -> Species:
    """The pigeon body plan of 3D-POP (2 rigid bodies x 4 markers, 9 keypoints)."""
    return _default()


_cache: dict[str, Species] = {}


def _default() -> Species:
    if "pigeon" not in _cache:
        _cache["pigeon"] = read_species(resource_path("species", "pigeon.toml"))
    return _cache["pigeon"]
