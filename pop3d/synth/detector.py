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
* points outside the image: empty (NaN) x, y and likelihood.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["Detections", "simulate_detector", "write_dlc_csv", "REF_LENGTH_PX"]

REF_LENGTH_PX = 2600.0 * 250.0 / 3500.0  #: bird length at 3.5 m from a 4K camera


class Detections:
    """Detector output and what it did.

    Attributes
    ----------
    xy : (C, F, B, K, 2) float64 px, NaN = no detection.
    likelihood : (C, F, B, K) float64.
    gross : (C, F, B, K) bool, gross errors.
    sigma : (C, F, B, K) float64, px, noise sigma used.
    """

    def __init__(self, xy, likelihood, gross, sigma):
        self.xy, self.likelihood, self.gross, self.sigma = xy, likelihood, gross, sigma


def _partner(species) -> np.ndarray:
    names = species.keypoint_names
    out = np.arange(len(names))
    for a, b in species.flip_pairs:
        if a in names and b in names:
            out[names.index(a)], out[names.index(b)] = names.index(b), names.index(a)
    return out


def simulate_detector(species, cams, true2d, visible, depth, scales, rng: np.random.Generator,
                      sigma_4k: float = 3.0, gross_rate: float = 0.03) -> Detections:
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
    """
    kp = species.keypoint_point_index
    t = true2d[:, :, :, kp]
    vis = visible[:, :, :, kp]
    fx = np.array([c.K[0, 0] for c in cams])[:, None, None]
    length = fx * 250.0 * np.asarray(scales)[None, None, :] / np.maximum(depth, 1.0)
    sigma = (sigma_4k * length / REF_LENGTH_PX)[..., None] * np.where(vis, 1.0, 3.0)
    xy = t + rng.normal(size=t.shape) * sigma[..., None]
    lik = np.where(vis, 1.0 - 0.15 * rng.beta(1.0, 4.0, vis.shape), rng.uniform(0.02, 0.45, vis.shape))
    gross = rng.random(vis.shape) < gross_rate
    partner = _partner(species)
    other = np.where(partner == np.arange(kp.size), (np.arange(kp.size) + 1) % max(kp.size, 1), partner)
    swap = t[:, :, :, other] + rng.normal(size=t.shape) * sigma[..., None]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN birds (outside the image)
        lo, hi = np.nanmin(true2d, axis=3), np.nanmax(true2d, axis=3)
    grow = 0.3 * (hi - lo)
    anywhere = (lo - grow)[:, :, :, None] + rng.random(t.shape) * (hi - lo + 2 * grow)[:, :, :, None]
    wrong = np.where((rng.random(vis.shape) < 0.4)[..., None], swap, anywhere)
    xy = np.where(gross[..., None], wrong, xy)
    lik = np.where(gross, rng.uniform(0.2, 0.9, vis.shape), lik)
    missing = ~np.all(np.isfinite(t), axis=-1) | ~np.all(np.isfinite(xy), axis=-1)
    xy[missing] = np.nan
    lik[missing] = np.nan
    gross &= ~missing
    return Detections(xy, lik, gross, sigma)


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
    from ..export.dlc import write_dlc_predictions

    write_dlc_predictions(path, xy, likelihood, birds, bodyparts, scorer)
