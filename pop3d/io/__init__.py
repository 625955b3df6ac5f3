"""Reading and writing the 3D-POP dataset layout and its side files.

The names below load lazily (as ``pop3d``'s own API does): ``pop3d.io.layout`` or
``pop3d.io.metadata`` alone must not import pandas (about 0.45 s on this machine), which
``pop3d.io.dataset`` needs; ``pop3d --help`` imports the small ones.
"""

from __future__ import annotations

from ..lazy import lazy_exports

_API = {
    "read_sequence": "dataset", "write_sequence": "dataset", "resolve_sequence_dir": "dataset",
    "read_dataset": "dataset_index",
    "read_metadata": "metadata", "write_metadata": "metadata", "find_sequences": "metadata",
    "read_n6000": "n6000",
}

__all__ = sorted(_API)

__getattr__, __dir__ = lazy_exports(__name__, _API, globals())
