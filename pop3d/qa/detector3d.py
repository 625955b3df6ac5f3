"""Reviewer flag ``detector_3d``: is the annotation wrong, given every camera's detector?

A flag means "the annotation is wrong here": the detector's predictions of a body
part, triangulated in 3D from the views that agree with each other, put at least
``min_keypoints`` of its keypoints more than ``detector_min_error_mm`` from the
annotated keypoints, and the annotation explains the predictions significantly
worse than the triangulated points do. Steps, per (video frame, bird, keypoint):

1. noise model: a correct prediction misses the true point by a 2D Gaussian of
   sigma ``s_k * size`` px (``size = fx * L / depth`` the bird's size in that
   image, :func:`pop3d.qa.flags.bird_size_px`), widened by ``1 / sqrt(likelihood)``;
   ``s_k`` per keypoint is estimated from the data (median error / 1.1774, the
   Rayleigh median). Predictions below ``likelihood_threshold`` are not used.
2. known detector failures are explained away, view by view: a prediction that
   misses its own annotated keypoint (z > ``detector_inlier_sigmas``) but lands on
   the annotated left/right partner (a swap) or on the same keypoint of another bird
   (a bird taken for another, noise at the larger of the two birds' sizes) is not
   evidence against the annotation; and again in 3D after step 3: a triangulated
   keypoint within ``detector_min_error_mm`` of its annotated partner or of another
   bird's keypoint does not refute the annotation. This holds when the detector
   makes the same mistake in every view.
3. robust triangulation: all remaining views, and where one of them is off by
   more than ``detector_inlier_sigmas`` sigmas, every pair and leave-one-out subset;
   the subset with the most inlier views (then the lowest chi-square) wins. A
   keypoint is tested when >= 2 views agree.
4. a keypoint *refutes* the annotation when at least 2 of the agreeing views miss
   the annotated keypoint by more than ``detector_inlier_sigmas`` and the agreeing
   views outnumber those that confirm it (the annotation wins ties: two
   independent gross errors can meet on an epipolar line; with two views, one
   gross error always can);
5. test: ``D = sum over inlier views of z_annotation^2 - z_triangulated^2``
   (likelihood-weighted, in sigmas), summed over the body part's tested keypoints,
   is chi-square with ``3 x tested keypoints`` degrees of freedom when the
   annotation is right; flagged when its p-value is below ``alpha / units tested``
   (Bonferroni over the sequence) *and* >= ``min_keypoints`` keypoints refute the
   annotation by more than ``detector_min_error_mm``. Score: RMS 3D distance (mm)
   between the annotated and the triangulated keypoints. A body the detector puts
   more than ``detector_max_error_sizes`` bird radii (RMS keypoint radius) away is
   another animal taken for this one (its own annotation missing), not flagged but
   counted (``elsewhere``): a pose that far off is a marker-assignment fault, which
   the mo-cap flags see.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtrc  # = scipy.stats.chi2.sf(x, k), bit for bit; scipy.stats costs ~1 s to import

from pop3d.lens import lens_of, project, undistort

from .lastaxis import all_finite, distance

__all__ = ["Detector3D", "keypoint_partner", "noise_scale", "explained_by_detector",
           "robust_triangulation", "annotation_test"]

RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))   #: median of |N(0, I_2)|


@dataclass
class Detector3D:
    """What the 3D test saw.

    Attributes
    ----------
    mask : (F, B, NB) bool, flagged body parts
    score : (F, B, NB) float64, RMS annotation - triangulation distance, mm (0 where untested)
    distance : (F, B, K) float64, |triangulated - annotated keypoint|, mm, NaN = not tested
    explained : (C, F, B, K) bool, predictions explained as a detector swap
    noise : (K,) float64, per-keypoint noise scale, bird sizes
    elsewhere : (F, B, NB) bool, the detector agrees on a body more than
        ``detector_max_error_sizes`` bird radii away: another animal, not flagged
    """

    mask: np.ndarray
    score: np.ndarray
    distance: np.ndarray
    explained: np.ndarray
    noise: np.ndarray
    elsewhere: np.ndarray

    def summary(self, keypoints) -> dict:
        """JSON-ready counts and the noise model."""
        return {"flagged_units": int(self.mask.sum()),
                "tested_keypoints": int(np.isfinite(self.distance).sum()),
                "explained_predictions": int(self.explained.sum()),
                "elsewhere_units": int(self.elsewhere.sum()),
                "noise_bird_sizes": {k: _none(v) for k, v in zip(keypoints, self.noise)}}


def _none(v):
    return None if not np.isfinite(v) else round(float(v), 5)


def keypoint_partner(species) -> np.ndarray:
    """(K,) int: index of each keypoint's left/right partner (itself if none)."""
    names = list(species.keypoint_names)
    out = np.arange(len(names))
    for a, b in species.flip_pairs:
        if a in names and b in names:
            out[names.index(a)], out[names.index(b)] = names.index(b), names.index(a)
    return out


def noise_scale(pred_px, ann_px, size_px, usable) -> np.ndarray:
    """Per-keypoint detector noise sigma in bird sizes (robust: Rayleigh median).

    Parameters
    ----------
    pred_px, ann_px : (C, F, B, K, 2) float64, px
    size_px : (C, F, B) float64, px
    usable : (C, F, B, K) bool

    Returns
    -------
    (K,) float64, NaN where a keypoint has no usable prediction
    """
    e = distance(pred_px, ann_px) / size_px[..., None]
    e = np.where(usable, e, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(e.reshape(-1, e.shape[-1]), axis=0) / RAYLEIGH_MEDIAN


def explained_by_detector(pred_px, ann_px, sigma_px, partner, z_in: float, miss_px=None) -> np.ndarray:
    """Predictions that miss their keypoint but hit its partner or another bird's.

    Parameters
    ----------
    pred_px, ann_px : (C, F, B, K, 2) float64, px
    sigma_px : (C, F, B, K) float64, px
    partner : (K,) int
    z_in : float, inlier radius in sigmas
    miss_px : (C, F, B, K) float64, optional, ``|pred_px - ann_px|`` px when the caller has it

    Returns
    -------
    (C, F, B, K) bool
    """
    if miss_px is None:
        miss_px = distance(pred_px, ann_px)
    B, K = sigma_px.shape[2:]
    ann, sigma = np.reshape(ann_px, (-1, 2)), np.reshape(sigma_px, -1)
    with np.errstate(invalid="ignore"):
        miss = miss_px / sigma_px > z_in
        i = np.flatnonzero(miss)                                       # only misses can be explained
        b, k = (i // K) % B, i % K                                     # flat (C, F, B, K) index
        p, sig = np.reshape(pred_px, (-1, 2))[i], sigma[i]
        mate = i + (partner[k] - k)
        hit = (partner[k] != k) & (distance(p, ann[mate]) / sig <= z_in)
        for shift in range(1, B):
            o = i + (((b - shift) % B) - b) * K                        # another bird
            scale = np.fmax(sig, sigma[o])                             # noise at either bird's size
            hit |= distance(p, ann[o]) / scale <= z_in
    out = np.zeros(miss.shape, bool)
    out.reshape(-1)[i[hit]] = True
    return out


def _z(X, px, sigma, lenses):
    """(C, N) reprojection error of X (N, 3) in sigmas, and (C, N) depth of X in each camera, mm."""
    proj, depth = zip(*(project(ln, X) for ln in lenses))
    return np.stack([distance(q, p) for q, p in zip(proj, px)]) / sigma, np.stack(depth)


def robust_triangulation(px, sigma, cams, z_in: float):
    """Triangulate N points from the views that agree (most inliers, then lowest chi-square).

    Parameters
    ----------
    px : (C, N, 2) float64, px, NaN = view not used
    sigma : (C, N) float64, px
    cams : sequence of C Camera
    z_in : float, inlier radius in sigmas

    Returns
    -------
    X : (N, 3) float64, world mm, NaN where fewer than 2 views agree
    inlier : (C, N) bool
    z : (C, N) float64, reprojection error of X in sigmas (NaN where X or the view is missing)
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)                  # all-NaN views
        return _robust_triangulation(px, sigma, cams, z_in)


def _view_normals(norm_xy, obs, lenses, centre, scale) -> np.ndarray:
    """(C, 16, N) each view's share of the DLT normal matrix (:func:`pop3d.pipeline.triangulate.dlt`'s
    ``M``, zero where the view is not observed): any subset's ``M`` is the sum of its views', so
    every view subset reuses them. Element-wise (``einsum``, no BLAS threads)."""
    Ps = np.array([np.hstack([ln.R, ((ln.R @ centre + ln.t) / scale)[:, None]]) for ln in lenses])
    P1, P2, P3 = Ps[:, 0], Ps[:, 1], Ps[:, 2]                              # (C, 4)

    def outer(a, b):
        return np.einsum("ci,cj->cij", a, b)

    consts = np.stack([outer(P3, P3), -(outer(P3, P1) + outer(P1, P3)),
                       -(outer(P3, P2) + outer(P2, P3)), outer(P1, P1) + outer(P2, P2)], axis=1)
    u = np.where(obs, norm_xy[..., 0], 0.0)
    v = np.where(obs, norm_xy[..., 1], 0.0)
    feats = np.stack([u * u + v * v, u, v, obs.astype(np.float64)], axis=1)       # (C, 4, N)
    return np.einsum("cje,cjn->cen", consts.reshape(len(lenses), 4, 16), feats)


def _solve_normals(M, centre, scale) -> np.ndarray:
    """(N, 3) world mm from (16, N) normal matrices: smallest eigenvector as in ``dlt``."""
    from pop3d.pipeline.triangulate import _adjugate4

    adj = _adjugate4(M.reshape(4, 4, -1))
    h = adj[:, 3].copy()
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(4):
            h /= np.sqrt((h * h).sum(0))
            h = (adj * h[None]).sum(1)
        h = (h / np.sqrt((h * h).sum(0))).T
        return centre + scale * h[:, :3] / h[:, 3:4]


def _robust_triangulation(px, sigma, cams, z_in: float):
    """:func:`robust_triangulation` without the warnings filter (linear DLT on undistorted
    points, each pixel undistorted once and each view's normal matrix built once for all view subsets)."""
    from pop3d.pipeline.triangulate import _normaliser

    C, N = px.shape[:2]
    lenses = [lens_of(cam) for cam in cams]
    obs = all_finite(px)
    norm_xy = np.full((C, N, 2), np.nan)
    for c, ln in enumerate(lenses):      # only the observed pixels (NaN stays NaN; same iterations)
        norm_xy[c, obs[c]] = undistort(ln, px[c, obs[c]])
    centre, scale = _normaliser(lenses)
    Mv = _view_normals(norm_xy, obs, lenses, centre, scale)
    X = _solve_normals(Mv.sum(0), centre, scale)
    X[obs.sum(0) < 2] = np.nan
    z, depth = _z(X, px, sigma, lenses)
    with np.errstate(invalid="ignore"):
        inl = obs & (z <= z_in)
        todo = np.flatnonzero((obs.sum(0) >= 3) & (np.where(obs, z, 0.0).max(0) > z_in))
    if todo.size:
        sub_px, sub_sig, sub_obs, sub_M = px[:, todo], sigma[:, todo], obs[:, todo], Mv[:, :, todo]
        best, keep = _best_subset(sub_px, sub_sig, sub_obs, sub_M, lenses, centre, scale, z_in)
        X[todo] = np.where(keep[:, None], _solve_normals((sub_M * best[:, None]).sum(0), centre, scale),
                           np.nan)
        inl[:, todo] = best & keep
        z[:, todo], depth[:, todo] = _z(X[todo], sub_px, sub_sig, lenses)
    with np.errstate(invalid="ignore"):
        behind = (depth <= 0) & inl
    X[(inl.sum(0) < 2) | behind.any(0)] = np.nan
    found = all_finite(X)
    z[:, ~found] = np.nan
    return X, inl & found[None], z


def _best_subset(px, sigma, obs, Mv, lenses, centre, scale, z_in):
    """(C, N) inlier views of the best view subset (every pair, and every leave-one-out subset
    when C > 3: most inliers, then lowest chi-square) and (N,) whether it has >= 2 inliers."""
    C, N = obs.shape
    subsets = list(itertools.combinations(range(C), 2))
    subsets += [tuple(sorted(set(range(C)) - {c})) for c in range(C)] if C > 3 else []
    key = np.stack([np.full(N, -1.0), np.full(N, np.inf)])
    best = np.zeros((C, N), bool)
    for views in subsets:
        use = obs[list(views)]
        Xs = _solve_normals(Mv[list(views)].sum(0), centre, scale)
        zs = _z(Xs, px, sigma, lenses)[0]
        with np.errstate(invalid="ignore"):
            i = obs & (zs <= z_in) & (use.sum(0) >= 2)
        n, c2 = i.sum(0).astype(float), np.where(i, zs ** 2, 0.0).sum(0)
        better = (n >= 2) & ((n > key[0]) | ((n == key[0]) & (c2 < key[1])))
        key[:, better] = np.stack([n, c2])[:, better]
        best[:, better] = i[:, better]
    return best, best.sum(0) >= 2


#: frames per block of :func:`annotation_test`: bounds its memory (a 36k-frame, 10-bird
#: sequence in one block needs several GiB) without changing any result
CHUNK_FRAMES = 1024
#: threads working on blocks of frames at once
BLOCK_THREADS = 2


def annotation_test(pred_px, likelihood, cams, ann3, size_px, species, posed, cfg) -> Detector3D:
    """The ``detector_3d`` reviewer flag (see the module docstring).

    Parameters
    ----------
    pred_px : (C, F, B, K, 2) float64, px, NaN = missing
    likelihood : (C, F, B, K) float64
    cams : sequence of C Camera
    ann3 : (F, B, K, 3) float64, annotated keypoints, world mm, NaN = missing
    size_px : (C, F, B) float64, bird size in each image, px
    species : pop3d.species.Species
    posed : (F, B, NB) bool
    cfg : pop3d.qa.flags.FlagConfig

    The frames are processed in blocks of :data:`CHUNK_FRAMES` (every step but the
    noise model and the Bonferroni level is per frame), so memory stays bounded; the
    annotated keypoints' projections (C, F, B, K, 2) float64 are kept from the noise
    model's pass to the test's (0.2 GiB at 36,000 frames x 10 birds, one projection less).
    """
    cams = list(cams)
    likelihood = np.asarray(likelihood)
    C, F, B, K = likelihood.shape
    blocks = [slice(s, min(s + CHUNK_FRAMES, F)) for s in range(0, F, CHUNK_FRAMES)]
    noise, seen = _noise_model(pred_px, likelihood, cams, ann3, size_px, cfg, blocks)
    stat, dist = np.zeros((F, B, K)), np.full((F, B, K), np.nan)
    refuted, explained = np.zeros((F, B, K), bool), np.zeros((C, F, B, K), bool)
    _each_block(lambda sl: _test_block(pred_px[:, sl], likelihood[:, sl], cams, ann3[sl], size_px[:, sl],
                                       species, posed[sl], cfg, noise, seen.pop(sl.start),
                                       (stat[sl], dist[sl], refuted[sl], explained[:, sl])), blocks)
    kb = np.asarray(species.keypoint_body)
    return _body_decision(stat, dist, refuted, kb, posed, explained, noise, _bird_radius(ann3), cfg)


def _noise_model(pred_px, likelihood, cams, ann3, size_px, cfg, blocks):
    """(K,) :func:`noise_scale` of the usable predictions, their errors found block by block,
    and each block's :func:`_usable` (block start -> (annotated px, usable)) for the test to reuse.

    Each keypoint's median is taken over its usable errors gathered from the blocks: the
    same values as ``np.nanmedian`` of the whole (C, F, B, K) error array (a median does not
    depend on the order), without that array or nanmedian's per-column copies."""
    K = likelihood.shape[-1]
    found: dict = {}
    seen: dict = {}

    def one(sl):
        seen[sl.start] = _usable(pred_px[:, sl], likelihood[:, sl], cams, ann3[sl], size_px[:, sl], cfg)
        found[sl.start] = _block_errors(pred_px[:, sl], *seen[sl.start], size_px[:, sl])

    _each_block(one, blocks)
    median = np.full(K, np.nan)
    for k in range(K):
        x = np.concatenate([found[sl.start][k] for sl in blocks])
        if x.size:
            median[k] = np.median(x)
    return median / RAYLEIGH_MEDIAN, seen


def _block_errors(pred_px, ann_px, usable, size_px) -> list:
    """A block's usable detector errors in bird sizes, one (n_k,) array per keypoint (NaN left out)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        e = distance(pred_px, ann_px) / size_px[..., None]
    keep = usable & ~np.isnan(e)
    return [e[..., k][keep[..., k]] for k in range(e.shape[-1])]


def _each_block(work, blocks) -> None:
    """``work(block)`` for every block of frames, on :data:`BLOCK_THREADS` threads (numpy releases
    the GIL in its array passes; each block writes only its own frames, so the results are
    those of one block after the other). NumPy's RuntimeWarnings (all-NaN views) are silenced
    here, by this thread: ``warnings.catch_warnings`` in the workers would race."""
    from concurrent.futures import ThreadPoolExecutor

    with warnings.catch_warnings(), ThreadPoolExecutor(BLOCK_THREADS) as pool:
        warnings.simplefilter("ignore", RuntimeWarning)
        for done in [pool.submit(work, sl) for sl in blocks]:
            done.result()


def _usable(pred_px, likelihood, cams, ann3, size_px, cfg):
    """Annotated keypoints projected (C, F, B, K, 2) px, and the usable predictions (C, F, B, K)."""
    ann_px = np.stack([cam.project(ann3) for cam in cams])                # (C, F, B, K, 2)
    with np.errstate(invalid="ignore"):
        usable = (all_finite(pred_px) & all_finite(ann_px)
                  & (likelihood >= cfg.likelihood_threshold) & np.isfinite(size_px)[..., None])
    return ann_px, usable


def _test_block(pred_px, likelihood, cams, ann3, size_px, species, posed, cfg, noise, found, out) -> None:
    """Steps 2-4 of the module docstring on a block of frames, given the block's :func:`_usable`
    (``found``); fills ``out`` = (stat, dist, refuted, explained) views of the block."""
    stat, dist, refuted, explained_out = out
    F, B, K = ann3.shape[:3]
    ann_px, usable = found
    weight = np.clip(np.nan_to_num(likelihood), 1e-3, 1.0)
    sigma = noise[None, None, None] * size_px[..., None] / np.sqrt(weight)
    z_in = cfg.detector_inlier_sigmas
    miss_px = distance(pred_px, ann_px)                                 # (C, F, B, K) px
    explained = usable & explained_by_detector(pred_px, ann_px, sigma, keypoint_partner(species), z_in,
                                               miss_px)
    explained_out[...] = explained
    kb = np.asarray(species.keypoint_body)
    obs = usable & ~explained & posed[:, :, kb][None]
    cand = obs.sum(0) >= 2                                                # (F, B, K)
    f, b, k = np.nonzero(cand)
    px = np.where(obs[:, f, b, k, None], pred_px[:, f, b, k], np.nan)
    X, inl, z_tri = _robust_triangulation(px, sigma[:, f, b, k], cams, z_in)  # warnings: _each_block
    z_ann = miss_px[:, f, b, k] / sigma[:, f, b, k]
    with np.errstate(invalid="ignore"):
        support = (obs[:, f, b, k] & (z_ann <= z_in)).sum(0)
        against = (inl & (z_ann > z_in)).sum(0)
    d2 = np.where(inl, z_ann ** 2 - z_tri ** 2, 0.0).sum(0)              # (N,)
    tested = inl.sum(0) >= 2
    dist[f[tested], b[tested], k[tested]] = distance(X, ann3[f, b, k])[tested]
    stat[f[tested], b[tested], k[tested]] = d2[tested]
    maybe = np.flatnonzero(tested & (against >= 2) & (inl.sum(0) > support))
    alt = _alternative_distance(X[maybe], ann3, f[maybe], b[maybe], k[maybe], keypoint_partner(species))
    keep = maybe[~(alt <= cfg.detector_min_error_mm)]
    refuted[f[keep], b[keep], k[keep]] = True


def _alternative_distance(X, ann3, f, b, k, partner) -> np.ndarray:
    """(N,) mm from each triangulated keypoint to the nearest known detector confusion:
    its annotated left/right partner, or the same keypoint of another bird."""
    B = ann3.shape[1]
    d = [np.where(partner[k] != k, distance(X, ann3[f, b, partner[k]]), np.inf)]
    d += [distance(X, ann3[f, (b + s) % B, k]) for s in range(1, B)]
    d = np.stack(d)
    return np.where(np.isfinite(d), d, np.inf).min(axis=0)


def _bird_radius(ann3) -> np.ndarray:
    """(B,) mm: each bird's RMS keypoint radius (median over frames)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmean(ann3, axis=2, keepdims=True)
        radius = np.sqrt(np.nanmean(((ann3 - centre) ** 2).sum(-1), axis=2))      # (F, B)
        return np.nanmedian(radius, axis=0)


def _body_decision(stat, dist, refuted, kb, posed, explained, noise, radius, cfg) -> Detector3D:
    """Combine per-keypoint statistics into body-part flags (chi-square, Bonferroni, effect size)."""
    NB = posed.shape[-1]
    mask = np.zeros(posed.shape, bool)
    score = np.zeros(posed.shape)
    n_kp = np.stack([np.isfinite(dist[..., kb == n]).sum(-1) for n in range(NB)], -1)
    testable = posed & (n_kp >= cfg.min_keypoints)
    level = cfg.alpha / max(int(testable.sum()), 1)
    for n in range(NB):
        d = dist[..., kb == n]
        total = stat[..., kb == n].sum(-1)
        with np.errstate(invalid="ignore"):
            p = chdtrc(np.maximum(3 * n_kp[..., n], 1), total)
            far = ((d > cfg.detector_min_error_mm) & refuted[..., kb == n]).sum(-1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            score[..., n] = np.nan_to_num(np.sqrt(np.nanmean(d ** 2, axis=-1)))
        mask[..., n] = testable[..., n] & (p < level) & (far >= cfg.min_keypoints)
    with np.errstate(invalid="ignore"):
        elsewhere = mask & (score > cfg.detector_max_error_sizes * radius[None, :, None])
    return Detector3D(mask & ~elsewhere, np.where(elsewhere, 0.0, score), dist, explained, noise,
                      elsewhere)
