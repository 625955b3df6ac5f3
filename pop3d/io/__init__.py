"""Reading and writing the 3D-POP dataset layout and its side files.

The names below load lazily (as ``pop3d``'s own API does): ``pop3d.io.layout`` or
``pop3d.io.metadata`` alone must not import pandas (about 0.45 s on this machine), which
``pop3d.io.dataset`` needs; ``pop3d --help`` imports the small ones.
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "read_sequence": "dataset",
    "write_sequence": "dataset",
    "resolve_sequence_dir": "dataset",
    "read_dataset": "dataset_index",
    "read_metadata": "metadata",
    "write_metadata": "metadata",
    "find_sequences": "metadata",
    "read_n6000": "n6000",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    try:
        module = _API[name]
    except KeyError:
        raise AttributeError(f"module 'pop3d.io' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
