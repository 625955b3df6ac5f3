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


def _dict_points(path, d: dict, birds, names, dim: int, where: str) -> np.ndarray:
    out = np.full((len(birds), len(names), dim), np.nan)
    for bi, b in enumerate(birds):
        kp = d.get(b, {})
        if not isinstance(kp, dict):
            raise FormatError(path, f"{where}: points of {b!r} must be a dict")
        for ki, n in enumerate(names):
            if n in kp and kp[n] is not None:
                v = np.asarray(kp[n], dtype=float)
                if v.size != dim:
                    raise FormatError(path, f"{where}: {b}/{n} has {v.size} values, expected {dim}")
                out[bi, ki] = v
    return out


def _boxes(path, d: dict, birds, where: str) -> np.ndarray:
    out = np.full((len(birds), 4), np.nan)
    for bi, b in enumerate(birds):
        if b in d:
            v = np.asarray(d[b], dtype=float).ravel()
            if v.size != 4:
                raise FormatError(path, f"{where}: BBox of {b!r} must have 4 values")
            out[bi] = v
    return out


def read_n6000(path) -> N6000Set:
    """Read an N6000-style JSON (2D or 3D kind, detected from the entries)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except json.JSONDecodeError as exc:
        raise FormatError(path, f"not valid JSON: {exc.msg}", line=exc.lineno) from None
    if not isinstance(data, dict) or "Annotations" not in data:
        raise FormatError(path, "expected a JSON object with 'info' and 'Annotations'")
    info = data.get("info", {})
    names = list(info.get("Keypoints", []))
    anns = data["Annotations"]
    if not names and anns:
        first = anns[0].get("Keypoint3D", {})
        names = sorted({k for v in first.values() for k in v})
    kind = "3D" if anns and "CameraData" in anns[0] else "2D"
    images = []
    for i, a in enumerate(anns):
        where = f"Annotations[{i}]"
        try:
            birds = list(a["BirdID"])
            img = N6000Image(int(a["Image-ID"]), birds,
                             _dict_points(path, a.get("Keypoint3D", {}), birds, names, 3, where))
        except KeyError as exc:
            raise FormatError(path, f"{where}: missing field {exc.args[0]!r}") from None
        views = a.get("CameraData") if kind == "3D" else [a]
        for v in views:
            img.views.append({
                "camera": v.get("CamName", ""), "path": v.get("Path", ""),
                "keypoints2d": _dict_points(path, v.get("Keypoint2D", {}), birds, names, 2, where),
                "bbox": _boxes(path, v.get("BBox", {}), birds, where)})
        images.append(img)
    return N6000Set(path, kind, info, names, images)
