"""Simulated manual annotation from a synthetic sequence's ``GroundTruth/`` (``pop3d annotate-sim``).

Frames: ``n_frames`` video frames, one drawn at random from each of ``n_frames``
equal stretches of the video (a human spreads them too), then moved into the span the
sync maps (between its first and last pair) where outside it. Two sequences of one
recording whose sync files end differently (``pop3d assemble`` puts its end pairs up to
a few frames inwards, on frames that round to whole mo-cap frames) so draw the same frames
and, with the same seed, the same clicks: their templates differ only by what the two
sequences hold, not by which frames were clicked.
Clicks: the true 2D of every keypoint that is truly visible (ground-truth
visibility: inside the image and not occluded) plus Gaussian noise of
``noise_px`` per axis; keypoints inside the image but occluded are marked
"not visible"; the rest are left unannotated. Written through the same undoable
command as a person's clicks, to the native file and the reference ``CamN_T.csv``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import Pop3dError
from ..io.csvtable import read_table
from ..io.layout import columns_2d, columns_3d, sequence_files
from ..annotation.store import NOT_VISIBLE, AnnotationStore, SetPoints

__all__ = ["read_truth_points", "choose_frames", "simulate_clicks", "annotate_sim"]


def read_truth_points(seq, what: str = "2d") -> np.ndarray:
    """Ground-truth points of a synthetic sequence.

    Returns
    -------
    (C, F, B, P, 2) px for ``"2d"``; (F, B, P, 3) world mm for ``"3d"``. NaN = missing.
    """
    gt = Path(seq.path) / "GroundTruth"
    if not gt.is_dir():
        raise Pop3dError(f"{seq.path}: no GroundTruth/ folder (only synthetic sequences have one)")
    pts = seq.species.point_names
    if what == "3d":
        tab = read_table(sequence_files(gt, seq.name, seq.cameras[0].name)["keypoint3d"])
        return _ordered(tab, columns_3d(seq.birds, pts), 3, len(seq.birds), len(pts))
    out = []
    for cam in seq.cameras:
        tab = read_table(sequence_files(gt, seq.name, cam.name)["keypoint2d"])
        out.append(_ordered(tab, columns_2d(seq.birds, pts), 2, len(seq.birds), len(pts)))
    return np.stack(out)


def _ordered(tab, cols, d, B, P):
    if list(tab.columns) != list(cols):
        pos = {c: i for i, c in enumerate(tab.columns)}
        missing = [c for c in cols if c not in pos]
        if missing:
            raise Pop3dError(f"{tab.path}: ground truth lacks columns {missing[:3]}...")
        vals = tab.values[:, [pos[c] for c in cols]]
    else:
        vals = tab.values
    F = int(tab.frames.max()) + 1 if len(tab.frames) else 0
    out = np.full((F, B * P * d), np.nan)
    out[tab.frames] = vals
    return out.reshape(F, B, P, d)


def choose_frames(first: int, last: int, n: int, rng, within: tuple[int, int] | None = None) -> np.ndarray:
    """(n,) sorted video frames, one at random from each of n equal stretches of [first, last].

    With ``within`` (lo, hi): the draws are then moved into [lo, hi] (clipped); when that makes two of them
    the same frame (stretches shorter than what lies outside), they are drawn within [lo, hi] instead.
    """
    if n < 1:
        raise Pop3dError(f"--frames must be at least 1, got {n}")
    lo_in, hi_in = (first, last) if within is None else within
    span = hi_in - lo_in + 1
    if n > span:
        raise Pop3dError(f"--frames {n} is more than the {span} frames between the first and last flash")
    edges = np.linspace(first, last + 1, n + 1)
    lo, hi = np.ceil(edges[:-1]).astype(int), np.ceil(edges[1:]).astype(int)
    frames = np.clip(np.array([rng.integers(a, max(a + 1, b)) for a, b in zip(lo, hi)], np.int64), lo_in, hi_in)
    if np.unique(frames).size < n:
        return choose_frames(lo_in, hi_in, n, rng)
    return frames


def simulate_clicks(truth2d, visibility, in_image, frames, noise_px, rng):
    """Entries for :class:`SetPoints`: (cam, frame, bird, keypoint index, value).

    Parameters
    ----------
    truth2d : (C, F, B, K, 2) px, keypoints only
    visibility : (C, F, B, K) bool, truly visible
    in_image : (C, F, B, K) bool
    frames : (Fa,) int
    """
    entries = []
    for f in frames:
        vis, ins = visibility[:, f], in_image[:, f]
        noise = rng.normal(0.0, noise_px, truth2d[:, f].shape)
        for c, b, k in zip(*np.nonzero(vis | ins)):
            if vis[c, b, k] and np.isfinite(truth2d[c, f, b, k]).all():
                entries.append((int(c), int(f), int(b), int(k), tuple(truth2d[c, f, b, k] + noise[c, b, k])))
            else:
                entries.append((int(c), int(f), int(b), int(k), NOT_VISIBLE))
    return entries


def _visibility(path: Path, truth_shape, kp) -> tuple[np.ndarray, np.ndarray]:
    """(visibility (C, F, B, K) bool, in_image (C, F, B, K) bool) of ``visibility.npz``, checked against the
    ground truth's (C, F, B, K, 2) shape ``truth_shape`` (``kp``: the keypoints' point indices)."""
    from ..io.npz import load_npz

    C, _, B, K = truth_shape[:4]
    z = load_npz(path)
    for name in ("visibility", "in_image"):
        if name not in z:
            raise Pop3dError(f"{path}: no {name!r} array")
    vis, ins = z["visibility"], z["in_image"]
    for name, a, k in (("visibility", vis, K), ("in_image", ins, int(np.max(kp)) + 1 if len(kp) else 0)):
        if a.ndim != 4 or a.shape[0] != C or a.shape[2] != B or a.shape[3] < k:
            raise Pop3dError(f"{path}: {name} has shape {a.shape}, expected ({C}, frames, {B}, {k}) "
                             "(cameras, frames, birds, points) as the ground truth")
    return vis.astype(bool), ins[..., kp].astype(bool)


def annotate_sim(ctx, n_frames: int = 5, noise_px: float = 2.0, seed: int = 0, history=None) -> dict:
    """Write simulated clicks for a synthetic sequence into the workspace ``Data/``."""
    seq = ctx.seq
    gt = Path(seq.path) / "GroundTruth"
    if not (gt / "visibility.npz").exists():
        raise Pop3dError(f"{gt}: no visibility.npz (not a pop3d synthetic sequence?)")
    if noise_px < 0:
        raise Pop3dError(f"--noise-px must be >= 0, got {noise_px}")
    if not seq.birds:
        raise Pop3dError(f"{seq.path}: no birds known (no metadata row for this sequence in Pop3DMetadata.csv "
                         "and no bird columns in its tables)")
    kp = seq.species.keypoint_point_index
    truth = read_truth_points(seq)[:, :, :, kp]
    vis, ins = _visibility(gt / "visibility.npz", truth.shape, kp)
    rng = np.random.default_rng(seed)
    s = seq.sync[0]
    F = min(truth.shape[1], vis.shape[1])
    frames = choose_frames(0, F - 1, n_frames, rng, within=(max(0, s.first), min(s.last, F - 1)))
    store = AnnotationStore([c.name for c in seq.cameras], seq.birds, list(seq.species.keypoint_names))
    cmd = SetPoints(store, simulate_clicks(truth, vis, ins, frames, noise_px, rng),
                    text=f"simulated clicks ({n_frames} frames, {noise_px} px)")
    if history is not None:
        history.push(cmd)
    else:
        cmd.redo()
    native = ctx.ws.write_annotations(store)
    refs = ctx.ws.write_reference_annotations(store)
    _, _, st = store.arrays()
    return {"frames": frames.tolist(), "clicks": int((st == 1).sum()), "not_visible": int((st == 2).sum()),
            "noise_px": noise_px, "seed": seed, "files": [str(native)] + [str(r) for r in refs]}
