"""The N6000-style image benchmark JSON (``Annotation/{Train,Val,Test}-{2D,3D}.json``).

Not COCO: ``{"info": {...}, "Annotations": [...]}``. A 3D entry has ``Image-ID``,
``BirdID`` (list), ``Keypoint3D`` ({bird: {kp: [x, y, z]}}, world mm) and
``CameraData`` (one per camera: ``CamName``, ``Path``, ``BBox`` ({bird: [x1, y1, x2,
y2]}, corners in px) and ``Keypoint2D`` ({bird: {kp: [x, y]}})). A 2D entry has
``Path``, ``Keypoint2D`` and ``BBox`` at the top level. Only the keypoints (no
markers) are present, named without the bird ID; index them by name, never by
position (the per-bird dicts are not in ``info.Keypoints`` order).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..names import check_name

__all__ = ["N6000Image", "N6000Set", "read_n6000"]


@dataclass
class N6000Image:
    """One sample.

    Attributes
    ----------
    image_id : int
    birds : list of str, (B,)
    keypoints3d : (B, K, 3) float64 world mm (NaN where absent)
    views : list of dict with ``camera``, ``path`` (relative), ``keypoints2d`` (B, K, 2) px,
        ``bbox`` (B, 4) x1, y1, x2, y2 px.
    """

    image_id: int
    birds: list[str]
    keypoints3d: np.ndarray
    views: list[dict] = field(default_factory=list)


@dataclass
class N6000Set:
    """A whole JSON file: ``info``, ``keypoints`` (K names, ``info.Keypoints``) and images."""

    path: Path
    kind: str
    info: dict
    keypoints: list[str]
    images: list[N6000Image]


def _numbers(path, value, dim: int, where: str) -> np.ndarray:
    """``value`` as ``dim`` floats (a flat list of numbers; null/NaN = missing), else FormatError."""
    if not isinstance(value, list) or len(value) != dim or not all(
            v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in value):
        raise FormatError(path, f"{where}: expected a list of {dim} numbers, got {_short(value)}")
    try:
        out = np.array([np.nan if v is None else v for v in value], dtype=np.float64)
    except OverflowError:
        raise FormatError(path, f"{where}: number too large") from None
    if np.isinf(out).any():
        raise FormatError(path, f"{where}: values must be finite, got {_short(value)}")
    return out


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _dict(path, value, where: str) -> dict:
    if not isinstance(value, dict):
        raise FormatError(path, f"{where} must be a JSON object, got {type(value).__name__}")
    return value


def _dict_points(path, d, birds, names, dim: int, where: str) -> np.ndarray:
    d = _dict(path, d, where)
    out = np.full((len(birds), len(names), dim), np.nan)
    for bi, b in enumerate(birds):
        kp = _dict(path, d.get(b, {}), f"{where}: points of {b!r}")
        for ki, n in enumerate(names):
            if n in kp and kp[n] is not None:
                out[bi, ki] = _numbers(path, kp[n], dim, f"{where}: {b}/{n}")
    return out


def _boxes(path, d, birds, where: str) -> np.ndarray:
    d = _dict(path, d, f"{where}: BBox")
    out = np.full((len(birds), 4), np.nan)
    for bi, b in enumerate(birds):
        if b in d and d[b] is not None:
            out[bi] = _numbers(path, d[b], 4, f"{where}: BBox of {b!r}")
    return out


def _load_json(path: Path):
    try:
        text = path.read_bytes().decode("utf-8-sig")
        return json.loads(text, parse_constant=_no_constant)
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise FormatError(path, f"not valid JSON: {exc.msg}", line=exc.lineno,
                          column=exc.colno) from None
    except (RecursionError, ValueError) as exc:
        raise FormatError(path, f"not valid JSON: {exc}") from None


def _no_constant(name: str):
    if name == "NaN":  # Python's json writes missing values so
        return float("nan")
    raise ValueError(f"{name} is not a finite number")


def _names(path, value, what: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise FormatError(path, f"{what} must be a list of strings, got {_short(value)}")
    if len(set(value)) != len(value):
        raise FormatError(path, f"{what} lists a name twice")
    return list(value)


def _image(path, a, i: int, names, kind: str) -> N6000Image:
    where = f"Annotations[{i}]"
    a = _dict(path, a, where)
    for key in ("BirdID", "Image-ID"):
        if key not in a:
            raise FormatError(path, f"{where}: missing field {key!r}")
    birds = [check_name(b, "bird", path, column=f"{where}.BirdID")
             for b in _names(path, a["BirdID"], f"{where}.BirdID")]
    image_id = a["Image-ID"]
    if isinstance(image_id, str) and image_id.strip().isdigit() and len(image_id) < 19:
        image_id = int(image_id)
    if not isinstance(image_id, int) or isinstance(image_id, bool) or not 0 <= image_id < 2**63:
        raise FormatError(path, f"{where}: Image-ID must be a non-negative integer, "
                                f"got {_short(image_id)}")
    img = N6000Image(image_id, birds,
                     _dict_points(path, a.get("Keypoint3D", {}), birds, names, 3, where))
    views = a.get("CameraData", []) if kind == "3D" else [a]
    if not isinstance(views, list):
        raise FormatError(path, f"{where}.CameraData must be a list")
    for j, v in enumerate(views):
        vw = f"{where}.CameraData[{j}]" if kind == "3D" else where
        v = _dict(path, v, vw)
        cam, rel = v.get("CamName", ""), v.get("Path", "")
        if not isinstance(cam, str) or not isinstance(rel, str):
            raise FormatError(path, f"{vw}: CamName and Path must be strings")
        if cam:
            check_name(cam, "camera", path, column=f"{vw}.CamName")
        img.views.append({
            "camera": cam, "path": rel,
            "keypoints2d": _dict_points(path, v.get("Keypoint2D", {}), birds, names, 2, vw),
            "bbox": _boxes(path, v.get("BBox", {}), birds, vw)})
    return img


def read_n6000(path: str | Path) -> N6000Set:
    """Read an N6000-style JSON (2D or 3D kind, detected from the entries).

    Raises
    ------
    FormatError
        Naming the file and the entry (``Annotations[i].field``) of the first problem:
        not UTF-8 JSON, a field of the wrong type, a bad bird or camera name, a
        coordinate list of the wrong length or with non-finite values.
    """
    path = Path(path)
    data = _load_json(path)
    if not isinstance(data, dict) or "Annotations" not in data:
        raise FormatError(path, "expected a JSON object with 'info' and 'Annotations'")
    info = _dict(path, data.get("info", {}), "info")
    anns = data["Annotations"]
    if not isinstance(anns, list):
        raise FormatError(path, f"Annotations must be a list, got {type(anns).__name__}")
    names = _names(path, info.get("Keypoints", []), "info.Keypoints")
    if not names and anns:
        first = _dict(path, _dict(path, anns[0], "Annotations[0]").get("Keypoint3D", {}),
                      "Annotations[0].Keypoint3D")
        names = sorted({k for v in first.values() if isinstance(v, dict) for k in v})
    kind = "3D" if anns and isinstance(anns[0], dict) and "CameraData" in anns[0] else "2D"
    images = [_image(path, a, i, names, kind) for i, a in enumerate(anns)]
    return N6000Set(path, kind, info, names, images)
