"""Simulated 2D keypoint detector (DeepLabCut-like) and its multi-animal CSV.

Model, per camera, frame, bird and keypoint (truth = the true 2D point):

* noise: isotropic Gaussian, ``sigma = sigma_4k * L / 186 px`` where ``L`` is the
  bird's length in the image (250 mm x body scale x fx / depth), i.e. ``sigma_4k``
  for a typical bird 3.5 m from a 4K camera, scaling with image size and distance;
  x3 when the point is occluded;
* likelihood: ~0.85-1.0 when visible, 0.02-0.45 when occluded;
* gross errors (``gross_rate``, default 3 % per keypoint): the point lands on its
  left/right partner (or another keypoint) or anywhere in the bird's box grown by
  30 %, with a likelihood of 0.2-0.9;
* correlated gross errors (``correlated_rate``, default 0: off): runs of 1-15
  frames in which the detector makes the *same* mistake in every camera, as real
  detectors do: the bird is mirrored (every left/right pair swapped, 60 %) or
  taken for another bird (its keypoints land on that bird's, 40 %), confidently
  (likelihood 0.85-1.0). ``correlated_rate`` is the share of (frame, bird) affected;
* points outside the image: empty (NaN) x, y and likelihood.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["Detections", "simulate_detector", "correlated_errors", "write_dlc_csv", "REF_LENGTH_PX"]

REF_LENGTH_PX = 2600.0 * 250.0 / 3500.0  #: bird length at 3.5 m from a 4K camera


class Detections:
    """Detector output and what it did.

    Attributes
    ----------
    xy : (C, F, B, K, 2) float64 px, NaN = no detection.
    likelihood : (C, F, B, K) float64.
    gross : (C, F, B, K) bool, gross errors.
    sigma : (C, F, B, K) float64, px, noise sigma used.
    correlated : (C, F, B, K) bool, gross errors made alike in every camera (also in ``gross``).
    """

    def __init__(self, xy, likelihood, gross, sigma, correlated=None):
        self.xy, self.likelihood, self.gross, self.sigma = xy, likelihood, gross, sigma
        self.correlated = np.zeros(gross.shape, bool) if correlated is None else correlated


def _partner(species) -> np.ndarray:
    names = species.keypoint_names
    out = np.arange(len(names))
    for a, b in species.flip_pairs:
        if a in names and b in names:
            out[names.index(a)], out[names.index(b)] = names.index(b), names.index(a)
    return out


def correlated_errors(species, true_kp2d, sigma, rng: np.random.Generator, rate: float,
                      max_frames: int = 15):
    """Gross errors made alike in every camera: mirrored birds and birds taken for others.

    Parameters
    ----------
    species : Species
    true_kp2d : (C, F, B, K, 2) float64 px, true keypoint projections (NaN outside the image)
    sigma : (C, F, B, K) float64 px, detector noise of a visible point (the detector is
        as sure of its mistake as of a clear view)
    rng : numpy Generator
    rate : float, share of (frame, bird) in such a run
    max_frames : int, runs last 1..max_frames frames

    Returns
    -------
    xy : (C, F, B, K, 2) float64 px, the wrong detections (NaN where not affected)
    mask : (C, F, B, K) bool, affected and inside the image
    """
    C, F, B, K = sigma.shape
    event = np.zeros((F, B), np.int8)                     # 0 none, 1 mirrored, 2 another bird
    other = np.zeros((F, B), np.int64)
    mean_len = (1 + max_frames) / 2
    starts = np.argwhere(rng.random((F, B)) < rate / mean_len)
    kinds = np.where((rng.random(len(starts)) < 0.6) | (B < 2), 1, 2)
    lengths = rng.integers(1, max_frames + 1, len(starts))
    shifts = rng.integers(1, max(B, 2), len(starts))
    for (f, b), kind, n, sh in zip(starts, kinds, lengths, shifts):
        event[f:f + n, b] = kind
        other[f:f + n, b] = (b + sh) % B
    partner = _partner(species)
    mirrored = true_kp2d[:, :, :, partner]
    fb = np.arange(F)[:, None]
    taken = true_kp2d[:, fb, other]                        # (C, F, B, K, 2)
    wrong = np.where((event == 1)[None, :, :, None, None], mirrored, taken)
    wrong = wrong + rng.normal(size=wrong.shape) * sigma[..., None]
    moved = np.where((event == 1)[..., None], partner != np.arange(K), True)   # (F, B, K)
    mask = (event > 0)[None, ..., None] & moved[None] & np.isfinite(wrong).all(-1) \
        & np.isfinite(true_kp2d).all(-1)
    return np.where(mask[..., None], wrong, np.nan), mask


def _gross_errors(species, t, true2d, sigma, gross, rng: np.random.Generator) -> np.ndarray:
    """(G, 2) px: the wrong detections at the G gross-error entries of ``gross`` (C order).

    A gross error is, with probability 0.4, the point's partner (or the next keypoint)
    plus noise, else a uniform point in the bird's box grown by 30 %. The random numbers
    are drawn for every (camera, frame, bird, keypoint), as if for whole arrays, but one
    camera at a time, and only the gross entries are kept (the same stream and values as
    whole-array draws: a Generator's draws do not depend on how they are split).

    Parameters
    ----------
    t : (C, F, B, K, 2) float64 px, true keypoints; true2d : (C, F, B, P, 2), every point.
    sigma : (C, F, B, K) float64 px; gross : (C, F, B, K) bool.
    """
    partner = _partner(species)
    K = t.shape[3]
    other = np.where(partner == np.arange(K), (np.arange(K) + 1) % max(K, 1), partner)
    c, f, b, k = np.nonzero(gross)
    cams = np.searchsorted(c, np.arange(t.shape[0] + 1))     # gross entries of camera i: cams[i]:cams[i+1]

    def at_gross(draw):
        """``draw()`` (one camera's whole array) for each camera in turn, at its gross entries."""
        return np.concatenate([draw()[f[s:e], b[s:e], k[s:e]] for s, e in zip(cams[:-1], cams[1:])])

    swap = t[c, f, b, other[k]] + at_gross(lambda: rng.normal(size=t.shape[1:])) * sigma[c, f, b, k, None]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN birds (outside the image)
        lo, hi = np.nanmin(true2d, axis=3), np.nanmax(true2d, axis=3)
    grow = 0.3 * (hi - lo)
    anywhere = (lo - grow)[c, f, b] + at_gross(lambda: rng.random(t.shape[1:])) * (hi - lo + 2 * grow)[c, f, b]
    choice = at_gross(lambda: rng.random(gross.shape[1:])) < 0.4
    return np.where(choice[:, None], swap, anywhere)


def simulate_detector(species, cams, true2d, visible, depth, scales, rng: np.random.Generator,
                      sigma_4k: float = 3.0, gross_rate: float = 0.03,
                      correlated_rate: float = 0.0) -> Detections:
    """Simulate detections.

    Parameters
    ----------
    species : Species
    cams : list of Camera, (C,)
    true2d : (C, F, B, P, 2) float64 px, true projections (NaN outside the image).
    visible : (C, F, B, P) bool, true visibility.
    depth : (C, F, B) float64 mm, depth of each bird's trunk in each camera.
    scales : (B,) float, body size factors.
    rng : numpy Generator
    sigma_4k : float
        Noise sigma (px) for a typical bird at 4K.
    gross_rate : float
        Probability of a gross error per keypoint.
    correlated_rate : float
        Share of (frame, bird) with the same gross error in every camera (see
        :func:`correlated_errors`); 0 leaves the random stream untouched.
    """
    kp = species.keypoint_point_index
    t = true2d[:, :, :, kp]
    vis = visible[:, :, :, kp]
    fx = np.array([c.K[0, 0] for c in cams])[:, None, None]
    length = fx * 250.0 * np.asarray(scales)[None, None, :] / np.maximum(depth, 1.0)
    sigma = (sigma_4k * length / REF_LENGTH_PX)[..., None] * np.where(vis, 1.0, 3.0)
    # in place, in this order: the values (and the random stream) of ``t + N(0, 1) * sigma``
    xy = rng.normal(size=t.shape)
    xy *= sigma[..., None]
    xy += t
    lik = rng.beta(1.0, 4.0, vis.shape)
    lik *= 0.15
    np.subtract(1.0, lik, out=lik)
    np.copyto(lik, rng.uniform(0.02, 0.45, vis.shape), where=~vis)
    gross = rng.random(vis.shape) < gross_rate
    xy[gross] = _gross_errors(species, t, true2d, sigma, gross, rng)
    np.copyto(lik, rng.uniform(0.2, 0.9, vis.shape), where=gross)
    corr = np.zeros(vis.shape, bool)
    if correlated_rate > 0:
        visible_sigma = np.broadcast_to((sigma_4k * length / REF_LENGTH_PX)[..., None], vis.shape)
        cxy, corr = correlated_errors(species, t, visible_sigma, rng, correlated_rate)
        xy = np.where(corr[..., None], cxy, xy)
        lik = np.where(corr, rng.uniform(0.85, 1.0, vis.shape), lik)
        gross |= corr
    missing = ~np.all(np.isfinite(t), axis=-1) | ~np.all(np.isfinite(xy), axis=-1)
    xy[missing] = np.nan
    lik[missing] = np.nan
    gross &= ~missing
    return Detections(xy, lik, gross, sigma, corr & ~missing)


def write_dlc_csv(path, xy, likelihood, birds, bodyparts, scorer: str = "DLC_pop3dSynth") -> None:
    """Write one camera's detections as a DeepLabCut multi-animal CSV.

    DeepLabCut's own ``analyze_videos`` layout (:func:`pop3d.export.dlc.write_dlc_predictions`):
    four header rows (scorer / individuals / bodyparts / coords with x, y,
    likelihood), then one row per video frame indexed 0..F-1; empty fields for NaN.

    Parameters
    ----------
    xy : (F, B, K, 2) float px
    likelihood : (F, B, K) float
    birds : (B,) str, bodyparts : (K,) str
    """
    from ..io.dlc_tables import write_dlc_predictions

    write_dlc_predictions(path, xy, likelihood, birds, bodyparts, scorer)
