"""Strict JSON for every file and summary pop3d writes: NaN and infinities as null.

``json.dumps`` writes bare ``NaN``, which is not JSON; numpy values are not
serialisable at all. :func:`plain` makes a JSON-ready copy; :func:`dumps` writes it
with ``allow_nan=False`` so a missed case fails loudly instead of writing bad JSON.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["plain", "dumps"]


def plain(obj):
    """JSON-ready copy: numpy scalars/arrays to Python, NaN/inf to None, paths and other objects to str."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def dumps(obj, indent: int | None = 2) -> str:
    """Strict JSON text of ``obj`` (see :func:`plain`)."""
    return json.dumps(plain(obj), indent=indent, allow_nan=False)
