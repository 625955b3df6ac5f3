"""Synthetic 3D-POP sessions with ground truth (``pop3d synth``).

:func:`synthesize` writes a dataset root with one sequence in the published
layout (videos, calibration and sync pickles, annotation CSVs as the reference
pipeline would have made them from noisy mo-cap), the pipeline side files, DLC
predictions of a simulated detector, and ``GroundTruth/`` (true poses, templates,
annotation, visibility, injected faults, every parameter). See docs/synthetic.md.

Rendering uses its own projection (pinhole ray casting + ``cv2.remap``), never
:meth:`pop3d.camera.Camera.project`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .._version import __version__
from ..errors import Pop3dError
from ..species import Species, default_species, read_species

__all__ = ["synthesize", "run_synthesis", "SynthResult"]

_STREAMS = ("clocks", "rig", "birds", "motion", "mocap", "detector", "render")
#: longest session, s: the paper's longest sequence (20 min, 35,964 frames at 29.97 fps)
MAX_SECONDS = 1200.0


class SynthResult(dict):
    """Summary of a synthesis (a dict: paths, counts, timings)."""


def _check(birds, seconds, resolution, faults) -> tuple[int, int]:
    if not 1 <= int(birds) <= 12:
        raise Pop3dError(f"--birds must be 1-12, got {birds}")
    if not 0.5 <= float(seconds) <= MAX_SECONDS:
        raise Pop3dError(f"--seconds must be 0.5-{MAX_SECONDS:g} (the paper's longest sequence is 20 min), "
                         f"got {seconds}")
    if not 0 <= float(faults) <= 0.5:
        raise Pop3dError(f"--faults must be a fraction 0-0.5, got {faults}")
    w, h = (int(v) for v in resolution)
    if w < 64 or h < 36 or w % 2 or h % 2:
        raise Pop3dError(f"--resolution must be even and at least 64x36, got {w}x{h}")
    return w, h


def _species(species) -> Species:
    if species is None:
        return default_species()
    if isinstance(species, Species):
        return species
    return read_species(species)


def _date(rng: np.random.Generator) -> str:
    day = int(rng.integers(0, 40))
    d, m = (20 + day, 6) if day < 11 else (day - 10, 7)
    return f"{d:02d}{m:02d}2022"


def synthesize(out, birds: int = 3, seconds: float = 20.0, seed: int = 1, resolution=(3840, 2160),
               faults: float = 0.03, video: bool = True, species=None, progress: bool = True,
               jitter=0.3, sigma_px: float = 3.0, sequence: int = 1, workers: int = 1) -> Path:
    """Write a synthetic dataset root with one sequence and its ground truth.

    Parameters
    ----------
    out : str or Path
        Dataset root to create (or add a sequence to).
    birds : int
        B, 1-12 birds.
    seconds : float
        Video duration; the ~5 s LED period is adjusted to divide it (flash to flash).
    seed : int
        Everything is deterministic for a seed; ``video`` does not change the data.
    resolution : (W, H)
        Image size; K scales pixel-centre aware from 3840x2160.
    faults : float
        Share of video frames whose mo-cap pose is corrupted (default 0.03).
    video : bool
        Render and encode the four videos (False: everything else, much faster).
    species : Species, path or None
        Body plan (default pigeon).
    progress : bool
        tqdm bars on stderr.
    jitter : float or (3,) float
        Mo-cap marker noise sigma per world axis, mm.
    sigma_px : float
        Detector noise sigma for a typical bird at 4K, px.
    sequence : int
        Sequence number in the trial name and metadata.
    workers : int
        Processes that render the cameras in parallel (spawned; default 1 so that
        a script without an ``if __name__ == "__main__":`` guard works; the
        command line uses 2).

    Returns
    -------
    Path
        The sequence folder ``OUT/PigeonNN/SequenceS_nNN_DDMMYYYY``.
    """
    return run_synthesis(out, birds, seconds, seed, resolution, faults, video, species, progress,
                         jitter, sigma_px, sequence, workers)[0]


def run_synthesis(out, birds=3, seconds=20.0, seed=1, resolution=(3840, 2160), faults=0.03,
                  video=True, species=None, progress=True, jitter=0.3, sigma_px=3.0,
                  sequence=1, workers=1) -> tuple[Path, dict]:
    """:func:`synthesize`, also returning a JSON-ready summary (paths, counts, timings)."""
    from . import session as _session

    size = _check(birds, seconds, resolution, faults)
    sp = _species(species)
    rngs = dict(zip(_STREAMS, (np.random.default_rng(s) for s in
                               np.random.SeedSequence(int(seed)).spawn(len(_STREAMS)))))
    jit = np.broadcast_to(np.asarray(jitter, dtype=float), (3,)).copy()
    t0 = time.perf_counter()
    session = _session.simulate(sp, int(birds), float(seconds), size, float(faults), jit,
                                float(sigma_px), rngs, _date(rngs["birds"]), int(sequence), keep_prims=video)
    params = dict(version=__version__, seed=int(seed), birds=int(birds),
                  seconds_requested=float(seconds), resolution=list(size), faults=float(faults),
                  video=bool(video), sigma_px_4k=float(sigma_px), jitter_mm=jit.tolist(),
                  species_source=sp.source)
    seq_dir = _session.write(Path(out), session, rngs, video=video, progress=progress, params=params,
                             workers=workers)
    f = session.mocap.faults
    summary = SynthResult(
        root=str(Path(out)), sequence=str(seq_dir), trial=session.trial, birds=session.birds,
        cameras=[c.name for c in session.cams], resolution=list(size),
        video_frames=session.clocks.n_video, mocap_frames=session.clocks.n_mocap,
        fps="30000/1001", video=bool(video),
        faults={k: int(v) for k, v in f.kind.value_counts().items()},
        corrupted_video_frames=int((f.kind == "corrupted_pose").sum()),
        seconds=round(time.perf_counter() - t0, 3),
        timings={k: round(v, 3) for k, v in session.timings.items()})
    return seq_dir, summary
