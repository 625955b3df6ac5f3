"""pop3d: keypoint datasets of freely moving animals from mo-cap + multi-camera video.

Implements the 3D-POP approach (Naik, Chan et al., CVPR 2023). GUI-free: this
package never imports Qt, VTK or pyqtgraph. Conventions (world mm, z up; OpenCV
pixels; shapes C, F, T, B, P, K; NaN = missing) are in docs/architecture.md.

The public API is flat and loaded lazily::

    import pop3d
    seq = pop3d.read_sequence("Pigeon01/Sequence1_n01_01072022")
    X = pop3d.triangulate(points_2d, seq.cameras)
"""

from __future__ import annotations

from ._version import __version__
from .lazy import lazy_exports

_API = {
    "Camera": "pop3d.camera",
    "scale_pixels": "pop3d.camera",
    "Species": "pop3d.species",
    "read_species": "pop3d.species",
    "write_species": "pop3d.species",
    "default_species": "pop3d.species",
    "SyncMap": "pop3d.sync",
    "Sequence": "pop3d.sequence",
    "MocapData": "pop3d.mocap",
    "Workspace": "pop3d.workspace",
    "Pop3dError": "pop3d.errors",
    "FormatError": "pop3d.errors",
    "read_sequence": "pop3d.io.dataset",
    "write_sequence": "pop3d.io.dataset",
    "read_dataset": "pop3d.io.dataset_index",
    "read_metadata": "pop3d.io.metadata",
    "find_sequences": "pop3d.io.metadata",
    "read_n6000": "pop3d.io.n6000",
    "load_pickle": "pop3d.pickles",
    "dump_pickle": "pop3d.pickles",
    "triangulate": "pop3d.pipeline.triangulate",
    "gesd": "pop3d.qa.gesd",
    "read_vicon_csv": "pop3d.mocap.vicon",
    "read_c3d": "pop3d.mocap.c3d",
    "synthesize": "pop3d.synth",
}

__all__ = sorted(_API) + ["__version__"]

__getattr__, __dir__ = lazy_exports(__name__, _API, globals())
