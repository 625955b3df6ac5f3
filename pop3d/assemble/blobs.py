"""Mo-cap markers found in the video as bright blobs near their projections.

With a first pose (from the clicks) and a first sync (from the flashes), every
tracked marker of every bird is projected into every ``step``-th video frame.
One pass over the video collects the *candidates*: local maxima of the
"whiteness" (the darkest of the three colour channels: a grey-white marker is
bright in all three, the sand floor is not) that stand above their surroundings
by ``contrast`` grey levels (a local-contrast test, so a marker counts on the
bird as on the floor), differ from the static background (per-pixel median over
the video: floor texture and walls never move), and lie within ``search_px`` of
a projected marker. Each gets a sub-pixel centroid (the pixels above 10 % of its
peak over the local level, the whole ball rather than its highlight).

:func:`locate_markers` then associates the candidates with the markers over the
whole recording, coarse to fine: the first pose's error as an image shift, voted
by every (candidate, projection) pair per bird and 2 s window (nearly a shift
over the few per cent of the image a bird covers, but a different one for a near
and a far bird; balls under :data:`VOTE_RADIUS_PX` do not vote, a bird with none
takes the window's shift over every bird), then nearest projection with a ratio
test (the nearest marker at most half as far as the second, which must be at least
two ball diameters away, else the blob could be either or both) and a robust pose
over all frames (least squares trimmed to the matches within the radius, a consensus over the
whole recording), with a shrinking radius, in two rounds. The observations then
refine all cameras together (:mod:`pop3d.assemble.joint`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..calib.synccheck import interpolate_points
from ..errors import Pop3dError
from ..video.probe import iter_frames, probe_video

__all__ = ["MarkerBlobs", "Candidates", "find_candidates", "associate", "locate_markers", "find_marker_blobs",
           "static_background", "static_backgrounds", "whiteness", "luma", "MARKER_RADIUS_MM"]

MARKER_RADIUS_MM = 4.0  #: retro-reflective balls of 8 mm (3D-POP)
CENTROID_LEVEL = 0.1  #: share of a blob's peak (over the local level) below which its pixels do not count
#: expected ball radius (px) under which a marker does not vote for its bird's image shift: a ball under 1.6 px
#: across is not told from the bird's other small bright parts (at 1280x720 a far bird's white cere, 20-40 mm
#: below its head markers, won its vote in every window, was matched for them, and drew the pose 55 mm off)
VOTE_RADIUS_PX = 0.8


@dataclass
class MarkerBlobs:
    """Observations of mo-cap markers in one video: frames (N,), mo-cap columns (N,), px (N, 2);
    ``stats`` says how they were found (candidates, offset, matches per pass, RMS); ``radius_px`` (N,) the
    ball's expected radius in the image (px; empty when not known)."""

    frames: np.ndarray
    columns: np.ndarray
    px: np.ndarray
    stats: dict = field(default_factory=dict)
    radius_px: np.ndarray = field(default_factory=lambda: np.empty(0))

    def points3d(self, mocap, video_to_mocap) -> np.ndarray:
        """(N, 3) world mm of each observed marker at its frame through ``video_to_mocap``."""
        out = np.full((self.frames.size, 3), np.nan)
        mf = video_to_mocap(self.frames.astype(np.float64))
        for col in np.unique(self.columns):
            sel = self.columns == col
            out[sel] = interpolate_points(mocap.points[:, [col]], mocap.first_frame, mf[sel])[:, 0]
        return out


@dataclass
class Candidates:
    """Bright blobs near projected markers: video frames (N,), sub-pixel centres px (N, 2),
    contrast (N,) grey levels over the local level."""

    frames: np.ndarray
    px: np.ndarray
    contrast: np.ndarray


def whiteness(bgr: np.ndarray) -> np.ndarray:
    """(H, W) float32: the darkest channel of a BGR frame (a white marker is bright in all three)."""
    return bgr.min(axis=2).astype(np.float32)


def luma(bgr: np.ndarray) -> np.ndarray:
    """(H, W) float32 brightness of a BGR frame (BT.601 weights): the full-resolution plane of the video
    (a 4:2:0 video stores colour, hence :func:`whiteness`, at half resolution)."""
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)


def static_background(video, n: int = 48, of=whiteness) -> np.ndarray:
    """(H, W) float32 per-pixel median of ``of`` (:func:`whiteness`, :func:`luma`) of ``n`` frames spread over
    the video: what never moves."""
    return static_backgrounds(video, n, (of,))[0]


def static_backgrounds(video, n: int = 48, of=(whiteness, luma)) -> list:
    """:func:`static_background` of each function in ``of``, in one pass over the video."""
    total = probe_video(video).n_frames
    step = max(1, total // n) if total else 5
    frames = [[f(image) for f in of] for _, image in iter_frames(video, "bgr24", step)][:n]
    if not frames:
        raise Pop3dError(f"{video}: no frames")
    return [np.median(np.stack([fr[k] for fr in frames]), axis=0).astype(np.float32) for k in range(len(of))]


def _marker_tracks(cam, mocap, columns, video_to_mocap, n_frames: int):
    """Mo-cap ``columns`` at every video frame: X (F, M, 3) world mm, their projections (F, M, 2) px and
    expected ball radii (F, M) px."""
    mf = video_to_mocap(np.arange(n_frames, dtype=np.float64))
    X = interpolate_points(mocap.points[:, columns], mocap.first_frame, mf)  # (F, M, 3)
    uv = cam.project(X.reshape(-1, 3)).reshape(X.shape[0], X.shape[1], 2)
    z = (X.reshape(-1, 3) @ cam.R.T + cam.tvec)[:, 2].reshape(X.shape[:2])
    with np.errstate(invalid="ignore", divide="ignore"):
        rad = np.where(z > 0, cam.K[0, 0] * MARKER_RADIUS_MM / z, np.nan)
    uv[~(z > 0)] = np.nan
    return X, uv, rad


def _above(image, bg, box, radius: float):
    """Over the local level (k x k box mean, k about 5 ball radii) and, where lower, over the static
    background ``bg``, in ``box``: (over the local level, the lower of both) (h, w) each."""
    x0, y0, x1, y1 = box
    crop = image[y0:y1, x0:x1]
    k = 2 * int(np.ceil(2.5 * radius + 1.5)) + 1
    s = crop - cv2.blur(crop, (k, k))
    return s, np.minimum(s, crop - bg[y0:y1, x0:x1])


def _peaks_in(white, bg, box, near, search_px: float, radius: float, contrast: float, bg_contrast: float,
              bright=None):
    """Sub-pixel centres (n, 2) px and contrasts (n,) of the blobs in ``box`` (x0, y0, x1, y1) within
    ``search_px`` of a point of ``near`` (m, 2). The blobs are peaks of ``white`` (over ``bg``); their centres
    are taken on ``bright`` ((image, background), e.g. :func:`luma`'s) where given, else on ``white``."""
    x0, y0, x1, y1 = box
    # above the local level and above the static background: floor texture counts in neither peak nor centre
    s, both = _above(white, bg, box, radius)
    cs, cboth = (s, both) if bright is None else _above(bright[0], bright[1], box, radius)
    h = int(np.ceil(radius)) + 1
    peak = (s >= cv2.dilate(s, np.ones((2 * h - 1, 2 * h - 1), np.uint8))) & (s >= contrast) & (both >= bg_contrast)
    ys, xs = np.nonzero(peak)
    if ys.size == 0:
        return np.empty((0, 2)), np.empty(0)
    d = np.linalg.norm(np.stack([xs + x0, ys + y0], 1)[:, None] - near[None], axis=-1).min(1)
    keep = d <= search_px
    out, con = [], []
    taken = np.zeros(s.shape, bool)
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    for y, x in sorted(zip(ys[keep], xs[keep]), key=lambda p: -s[p]):
        if y < h or x < h or y + h >= s.shape[0] or x + h >= s.shape[1] or taken[y, x]:
            continue
        taken[y - h:y + h + 1, x - h:x + h + 1] = True  # one blob per ball
        w = np.clip(cboth[y - h:y + h + 1, x - h:x + h + 1] - CENTROID_LEVEL * cs[y, x], 0, None)
        if w.sum() <= 0:
            continue
        out.append((x0 + x + (w * xx).sum() / w.sum(), y0 + y + (w * yy).sum() / w.sum()))
        con.append(float(s[y, x]))
    return np.asarray(out, float).reshape(-1, 2), np.asarray(con, float)


def find_candidates(video, uv, rad, step: int = 1, search_px: float = 10.0, contrast: float = 12.0,
                    bg_contrast: float = 8.0) -> Candidates:
    """One pass over ``video``: the blobs within ``search_px`` of the projections ``uv`` (F, M, 2) px
    (expected ball radii ``rad`` (F, M) px) of every ``step``-th frame (see the module text)."""
    bg, bg_luma = static_backgrounds(video)
    h, w = bg.shape
    frames, pxs, cons = [], [], []
    for k, image in iter_frames(video, "bgr24", step, threads=True):
        if k >= uv.shape[0]:
            continue
        p = uv[k]
        p = p[np.isfinite(p).all(1) & (p[:, 0] > -search_px) & (p[:, 0] < w + search_px)
              & (p[:, 1] > -search_px) & (p[:, 1] < h + search_px)]
        if not p.size:
            continue
        r = float(np.nanmedian(rad[k]))
        pad = search_px + 3 * r + 6
        box = (max(int(p[:, 0].min() - pad), 0), max(int(p[:, 1].min() - pad), 0),
               min(int(p[:, 0].max() + pad) + 1, w), min(int(p[:, 1].max() + pad) + 1, h))
        if box[2] - box[0] < 8 or box[3] - box[1] < 8:
            continue
        c, con = _peaks_in(whiteness(image), bg, box, p, search_px, r, contrast, bg_contrast,
                           (luma(image), bg_luma))
        frames += [k] * len(c)
        pxs.append(c)
        cons.append(con)
    return Candidates(np.asarray(frames, np.int64), np.concatenate(pxs) if pxs else np.empty((0, 2)),
                      np.concatenate(cons) if cons else np.empty(0))


def associate(cands: Candidates, uv, rad, radius_px: float, ratio: float = 0.5, shift=(0.0, 0.0),
              min_sep_px: float = 0.0):
    """Candidates matched to markers: (candidate index (n,), marker index (n,)).

    A candidate is matched to its nearest projection (``uv`` (F, M, 2) px moved by ``shift``) when that
    is within ``radius_px`` (``shift`` (2,) or (F, M, 2) px), at most ``ratio`` times as far as the second nearest, and the second
    nearest is at least two ball diameters (``rad`` (F, M) px) and ``min_sep_px`` away; a marker matched by several
    candidates keeps none (the blob could be a highlight or a neighbour)."""
    if cands.frames.size == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    shift = np.asarray(shift, float)
    P = uv[cands.frames] + (shift[cands.frames] if shift.ndim == 3 else shift)  # (N, M, 2)
    d = np.linalg.norm(P - cands.px[:, None], axis=-1)
    d = np.where(np.isfinite(d), d, np.inf)
    order = np.argsort(d, axis=1)[:, :2]
    n = np.arange(d.shape[0])
    j1 = order[:, 0]
    d1 = d[n, j1]
    d2 = d[n, order[:, 1]] if d.shape[1] > 1 else np.full(d.shape[0], np.inf)
    sep = np.linalg.norm(P[n, order[:, 1]] - P[n, j1], axis=-1) if d.shape[1] > 1 else d2
    r = rad[cands.frames, j1]
    ok = (d1 <= radius_px) & (d1 <= ratio * d2) & ~(sep < np.maximum(4.0 * np.nan_to_num(r, nan=1.0), min_sep_px))
    key = cands.frames[ok] * d.shape[1] + j1[ok]
    uniq, counts = np.unique(key, return_counts=True)
    single = np.isin(key, uniq[counts == 1])
    idx = np.flatnonzero(ok)[single]
    return idx, j1[idx]


def _dominant_shift(cands: Candidates, uv, search_px: float, bin_px: float = 0.25) -> np.ndarray | None:
    """(2,) px: the first pose's error as one image shift, by voting: every (candidate, projection) pair
    of a frame within ``search_px`` votes for its offset; the right pairs all vote alike. None with
    fewer than 10 votes."""
    d = cands.px[:, None] - uv[cands.frames]  # (N, M, 2)
    d = d.reshape(-1, 2)
    d = d[np.isfinite(d).all(1) & (np.abs(d) < search_px).all(1)]
    if d.shape[0] < 10:
        return None
    bins = int(round(2 * search_px / bin_px))
    hist, ex, ey = np.histogram2d(d[:, 0], d[:, 1], bins=bins, range=[[-search_px, search_px]] * 2)
    votes = cv2.GaussianBlur(hist.astype(np.float32), (0, 0), 0.5 / bin_px)
    ix, iy = np.unravel_index(int(np.argmax(votes)), votes.shape)
    return np.array([(ex[ix] + ex[ix + 1]) / 2, (ey[iy] + ey[iy + 1]) / 2])


def _local_shifts(cands: Candidates, uv, groups, search_px: float, window: int = 60) -> np.ndarray:
    """(F, M, 2) px: :func:`_dominant_shift` per group of markers (a bird) and ``window`` frames (the first
    pose's error differs between a near and a far bird, and as a bird walks), voted by the markers whose
    ``uv`` (F, M, 2) px is finite; a bird with too few votes in a window takes the window's over every
    bird (0 when that too has too few)."""
    out = np.zeros(uv.shape)
    for w0 in range(0, uv.shape[0], window):
        sel = (cands.frames >= w0) & (cands.frames < w0 + window)
        sub = Candidates(cands.frames[sel], cands.px[sel], cands.contrast[sel])
        own = {g: _dominant_shift(sub, uv[:, groups == g], search_px) for g in np.unique(groups)}
        every = _dominant_shift(sub, uv, search_px) if any(v is None for v in own.values()) else None
        for g, v in own.items():
            out[w0:w0 + window, groups == g] = v if v is not None else (every if every is not None else 0.0)
    return out


def _pose(cam, X, px, inlier_px: float, rounds: int = 4):
    """(camera, inlier mask): LM from ``cam``'s pose (already within a few px) on the correspondences,
    trimmed to those within ``inlier_px`` after each round; None with fewer than 12."""
    ok = np.isfinite(X).all(1)
    inl = ok.copy()
    rvec, tvec = cam.rvec.copy(), cam.tvec.copy()
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    for _ in range(rounds):
        if inl.sum() < 12:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], px[inl], cam.K, cam.dist, rvec.reshape(3, 1),
                                          tvec.reshape(3, 1), criteria=crit)
        proj, _ = cv2.projectPoints(np.where(ok[:, None], X, 0), rvec, tvec, cam.K, cam.dist)
        inl = ok & (np.linalg.norm(proj.reshape(-1, 2) - px, axis=1) <= inlier_px)
    return (cam.with_pose(rvec.ravel(), tvec.ravel()), inl) if inl.sum() >= 12 else None


def locate_markers(cands: Candidates, cam, tracks, columns, search_px: float = 10.0,
                   radii_px=(2.0, 1.5), rounds: int = 2, groups=None) -> tuple[MarkerBlobs, object]:
    """Match the candidates to the markers over the whole recording, coarse to fine (module text).

    Parameters
    ----------
    tracks : (X (F, M, 3) world mm of the markers at every video frame, rad (F, M) px ball radii).
    columns : (M,) int, the mo-cap column of each marker; groups : (M,) int, its bird (default: one).

    Returns
    -------
    MarkerBlobs (the matches of the last pass) and the camera posed on them (``cam`` if too few).
    """
    X, rad = tracks
    stats: dict = {"n_candidates": int(cands.frames.size)}
    posed, matched, shifts = cam, [], []
    small = ~(np.nan_to_num(rad, nan=0.0) >= VOTE_RADIUS_PX)[..., None]  # (F, M, 1): balls that do not vote
    for _ in range(rounds):  # a wrong first match is voted away in the next round
        uv = posed.project(X.reshape(-1, 3)).reshape(X.shape[0], X.shape[1], 2)
        shift = _local_shifts(cands, np.where(small, np.nan, uv), np.zeros(uv.shape[1], int) if groups is None else np.asarray(groups),
                              search_px)
        shifts.append(round(float(np.median(np.linalg.norm(shift, axis=-1))), 2))
        for k, r in enumerate(radii_px):
            uv = posed.project(X.reshape(-1, 3)).reshape(uv.shape)
            ci, mj = associate(cands, uv, rad, r, shift=shift if k == 0 else (0.0, 0.0))
            got = _pose(posed, X[cands.frames[ci], mj], cands.px[ci], r)
            if got is None:
                break
            posed, inl = got
            matched.append(int(inl.sum()))
    stats["first_pose_offset_px"] = shifts  # median length of the voted shifts, per round
    stats["matches_per_pass"] = matched
    uv = posed.project(X.reshape(-1, 3)).reshape(uv.shape)
    ci, mj = associate(cands, uv, rad, radii_px[-1])
    e = np.linalg.norm(uv[cands.frames[ci], mj] - cands.px[ci], axis=1)
    stats["rms_px"] = float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")
    return MarkerBlobs(cands.frames[ci], np.asarray(columns)[mj], cands.px[ci], stats, rad[cands.frames[ci], mj]), posed


def find_marker_blobs(video, cam, mocap, columns, video_to_mocap, step: int = 1, search_px: float = 10.0,
                      contrast: float = 12.0) -> MarkerBlobs:
    """Mo-cap markers ``columns`` (M,), or (B, M) one row per bird (-1: none), found in ``video`` near their
    projections under ``cam``'s first pose.

    Parameters
    ----------
    cam : Camera with a first pose (from the clicks).
    mocap : MocapData; video_to_mocap : callable (N,) video frames -> (N,) mo-cap frames (the first sync).
    search_px : float, how far from its projection (first pose) a marker is looked for.
    contrast : float, grey levels a blob must stand above its surroundings.

    Returns
    -------
    MarkerBlobs, with ``stats``: candidates, the first pose's offset, matches per pass, RMS px.
    """
    columns = np.asarray(columns, np.int64)
    groups = np.repeat(np.arange(columns.shape[0]), columns.shape[1]) if columns.ndim == 2 else \
        np.zeros(columns.size, int)
    groups, columns = groups[columns.ravel() >= 0], columns.ravel()[columns.ravel() >= 0]
    n = probe_video(video).n_frames or sum(1 for _ in iter_frames(video, "gray"))
    X, uv, rad = _marker_tracks(cam, mocap, columns, video_to_mocap, n)
    cands = find_candidates(video, uv, rad, step, search_px, contrast)
    blobs, _ = locate_markers(cands, cam, (X, rad), columns, search_px, groups=groups)
    return blobs
