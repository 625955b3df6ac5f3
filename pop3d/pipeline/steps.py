"""The pipeline steps on a sequence folder and its workspace (what ``pop3d run`` does).

Inputs (the sequence's reference data folder, :func:`pop3d.io.layout.mocap_data_dir`):
``Raw3DTrackingData.csv``, ``<bird>.mp``; manual clicks in the workspace
``Data/T.annotations.csv`` (native) or, if that is absent, the reference
``Data/CamN_T.csv`` files. Every workspace file is read and written through the
:class:`~pop3d.workspace.Workspace` (its one reader and writer).

Outputs (workspace, default the sequence's data folder):

=================================  ===========================================
``Data/T.poses.npz``               poses per mo-cap frame (``pop3d poses``)
``Data/T.triangulated.csv``        triangulated clicks, flags (``pop3d triangulate``)
``Data/<bird>.customFeatures.txt`` keypoint template, reference format
``Data/<bird>.template.json``      the same with covariance, uncertainty, status, disagreeing views
``Data/T.template_status.csv``     status of every bird's keypoints (good | uncertain | refused, why)
``Data/T.customFeatures.txt``      all birds' templates (reference)
``Annotation/T-CamN-*.csv``        propagated results, published layout
``Annotation/T.propagation.npz``   the same arrays, native (``pop3d propagate``)
=================================  ===========================================
"""

from __future__ import annotations

import csv
import dataclasses
import io
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import commit_set, write_text
from ..errors import Pop3dError
from ..lock import workspace_lock
from ..video.probe import probe_video
from ..io.pipeline_files import marker_template_path, raw_tracking_path, read_marker_template, read_raw_tracking
from ..workspace import Workspace
from ..annotation.store import AnnotationStore
from .outputs import write_annotation
from .poses import PoseSeries, drop_suspect, fit_poses, poses_at_video_frames, smooth_poses
from .propagate import body_points, propagate
from .template import (GOOD, REFUSED, UNCERTAIN, TemplateLevels, body_noise, click_noise_px, click_triangulation,
                       solve_templates)
from .template_timing import offset_terms
from .triangulate import Flag, triangulate_points

__all__ = ["Context", "open_context", "load_annotations", "step_poses", "step_triangulate", "step_template",
           "step_propagate", "load_poses"]


@dataclass
class Context:
    """What every step needs: the sequence, its workspace and the marker templates."""

    seq: object
    ws: Workspace
    markers: dict
    _ratio: float = 0.0

    def __post_init__(self):
        self._ratio = self.nominal_ratio

    @property
    def trial(self) -> str:
        return self.seq.name

    @property
    def nominal_ratio(self) -> float:
        """Mo-cap frames per video frame expected: 100 Hz over the video's frame rate (29.97 if unknown)."""
        from .poses import NOMINAL_RATIO

        for p in self.seq.video_paths:
            if p is not None and Path(p).exists():
                try:
                    rate = probe_video(p).fps
                except Pop3dError:  # an unreadable video only loses the prior
                    rate = None
                if rate:
                    return 100.0 / rate
        return NOMINAL_RATIO

    @property
    def n_frames(self) -> int:
        """F, video frames to propagate (published table length, else up to the last flash)."""
        if max(self.seq.frame_counts or [0]) > 0:
            return int(max(self.seq.frame_counts))
        return int(max(s.last + 1 for s in self.seq.sync if s is not None))


def open_context(seq_path, workspace=None) -> Context:
    """Read the sequence (calibration, sync, frame count: no published table values),
    its marker templates, and open the workspace."""
    from ..io.dataset import read_sequence

    seq = read_sequence(seq_path, tables="none")
    if not seq.sync or any(s is None for s in seq.sync):
        missing = [c.name for c, s in zip(seq.cameras, seq.sync or [None] * len(seq.cameras)) if s is None]
        raise Pop3dError(f"{seq.path}: no SyncArray for {', '.join(missing)}: cannot map video to mo-cap time")
    ws = Workspace(seq.path, workspace)
    markers = {}
    for bird in seq.birds:
        p = marker_template_path(seq.path, bird)
        markers[bird] = read_marker_template(p, markers=[m for b in seq.species.bodies for m in b.markers])
        ws.note_read(p)
    _note_sequence_files(ws, seq)
    return Context(seq, ws, markers)


def _note_sequence_files(ws, seq) -> None:
    """Record the published files a step reads (calibration, sync) as inputs of its outputs."""
    from ..io.layout import sequence_files

    for cam in seq.camera_names:
        for key, p in sequence_files(seq.path, seq.name, cam).items():
            if key in ("intrinsics", "extrinsics", "sync") and Path(p).exists():
                ws.note_read(p)


# ----- poses ----------------------------------------------------------------------
def step_poses(ctx: Context, smooth_frames: float = 0.0) -> PoseSeries:
    """Fit every body in every mo-cap frame and save ``Data/T.poses.npz``.

    ``smooth_frames``: Gaussian sigma (mo-cap frames) of temporal smoothing
    (:func:`pop3d.pipeline.poses.smooth_poses`), 0 = none.
    """
    mocap = read_raw_tracking(raw_tracking_path(ctx.seq.path))
    ctx.ws.note_read(raw_tracking_path(ctx.seq.path))
    poses = smooth_poses(fit_poses(mocap, ctx.markers, ctx.seq.species, birds=ctx.seq.birds), smooth_frames)
    ctx.ws.write_poses(poses)
    return poses


def load_poses(ctx: Context) -> PoseSeries:
    """Poses from ``Data/T.poses.npz``, fitting them first when the file is missing."""
    poses = ctx.ws.read_poses()
    if poses is None or poses.birds != list(ctx.seq.birds):
        return step_poses(ctx)
    return poses


# ----- annotations -------------------------------------------------------------------
def load_annotations(ctx: Context) -> AnnotationStore:
    """The manual clicks: native ``Data/T.annotations.csv``, else reference ``Data/CamN_T.csv``."""
    sp = ctx.seq.species
    store = AnnotationStore([c.name for c in ctx.seq.cameras], ctx.seq.birds, list(sp.keypoint_names))
    native = ctx.ws.annotations_path
    if ctx.ws.read_annotations(store):
        return store
    if not ctx.ws.read_reference_annotations(store):
        raise Pop3dError(f"no manual annotations: neither {native} nor {native.parent}/CamN_{ctx.trial}.csv "
                         "(click in the app, or run `pop3d annotate-sim`)")
    return store


# ----- triangulation ------------------------------------------------------------------
def step_triangulate(ctx: Context, store: AnnotationStore | None = None) -> dict:
    """Triangulate every clicked (frame, bird, keypoint); write ``Data/T.triangulated.csv``."""
    store = store or load_annotations(ctx)
    frames, xy, _ = store.arrays()
    C, Fa, B, K, _ = xy.shape
    tr = triangulate_points(xy.reshape(C, -1, 2), ctx.seq.cameras)
    X = tr.points.reshape(Fa, B, K, 3)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "bird", "keypoint", "x", "y", "z", "n_views", "max_residual_px", "flags"])
    res = np.where(tr.used, tr.residuals, np.nan)
    seen = (np.isfinite(xy).all(-1).sum(0) > 0).reshape(-1)
    for i in np.flatnonzero(seen):
        f, b, k = np.unravel_index(i, (Fa, B, K))
        mr = np.nanmax(res[:, i]) if np.isfinite(res[:, i]).any() else np.nan
        w.writerow([int(frames[f]), store.birds[b], store.keypoints[k],
                    *("" if not np.isfinite(v) else f"{v:.4f}" for v in X[f, b, k]),
                    int(tr.n_views[i]), "" if not np.isfinite(mr) else f"{mr:.3f}", Flag.describe(int(tr.flags[i]))])
    write_text(ctx.ws.path("Data", f"{ctx.trial}.triangulated.csv"), buf.getvalue())
    flags = tr.flags[seen]
    return {"points": int(seen.sum()), "triangulated": int(np.isfinite(tr.points[seen, 0]).sum()),
            "flags": {f.name.lower(): int(((flags & f) > 0).sum()) for f in Flag if f},
            "residual_px_median": float(np.nanmedian(res)) if np.isfinite(res).any() else None,
            "problems": tr.problems([f"frame {frames[i // (B * K)]} {store.birds[(i // K) % B]} "
                                     f"{store.keypoints[i % K]}" for i in range(Fa * B * K)])[:200]}


# ----- templates -------------------------------------------------------------------------
def _marker_array(ctx):
    sp = ctx.seq.species
    n = max(len(b.markers) for b in sp.bodies)
    out = np.full((len(ctx.seq.birds), len(sp.bodies), n, 3), np.nan)
    for bi, bird in enumerate(ctx.seq.birds):
        for j, body in enumerate(sp.bodies):
            out[bi, j, :len(body.markers)] = [ctx.markers[bird][m] for m in body.markers]
    return out


def read_timing(ctx) -> dict:
    """Sync model and time offset (mo-cap frames) found by ``pop3d template``; defaults if none."""
    return ctx.ws.read_timing()


def _median_residual(poses):
    """(B, NB) median marker-fit residual of each body over the mo-cap frames, mm."""
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(poses.residual, axis=0)


def _solve_at(ctx, poses, frames, xy, noise, offset, model, sigma, reject=True, suspect_factor=5.0,
              levels=None, tail=True, med=None, curve=None, **solve_kw):
    sp = ctx.seq.species
    def at(d):
        return poses_at_video_frames(poses, ctx.seq.sync[0], frames=frames, model=model, offset=d,
                                     nominal_ratio=ctx._ratio)
    vp = at(offset)
    med = _median_residual(poses) if med is None else med
    suspect = np.isfinite(vp.t[..., 0]) & (vp.residual > suspect_factor * np.maximum(med, 1e-6))
    vp.R[suspect] = np.nan
    vp.t[suspect] = np.nan
    sol = solve_templates(xy, vp.R, vp.t, sp.keypoint_body, ctx.seq.cameras, noise, birds=ctx.seq.birds,
                          keypoints=list(sp.keypoint_names), frames=frames, sigma_click_px=sigma, reject=reject,
                          levels=levels, tail=tail, **offset_terms(at, offset, curve),  # curve: the offset's share
                          **solve_kw)
    return sol, vp, suspect


def _triangulation(ctx, xy):
    """The clicks' per-frame triangulation and click-noise estimate (:func:`~pop3d.pipeline.template.click_triangulation`)."""
    return click_triangulation(xy, ctx.seq.cameras)


def estimate_time_offset(ctx, poses, frames, xy, noise, model="auto", sigma=None, span=6.0, med=None, *, tri):
    """Time offset (mo-cap frames) between video and mo-cap that best explains the clicks.

    The flash pairs are quantised (a video frame sees a flash up to 33 ms after it
    starts), so the sync map can be off by a constant. The total GLS chi-square of
    the template solve is minimised over the offset (grid of 0.5 frames over
    +-``span``, then golden-section); the offset is kept only if it lowers the
    chi-square by more than 4 (else 0). ``med``: the bodies' median fit residuals
    (computed once here when not given); ``tri``: the clicks'
    :func:`~pop3d.pipeline.template.click_triangulation` (the same at every offset).
    """
    med = _median_residual(poses) if med is None else med

    def cost(d):  # only the cost is used: points to 1e-5 mm (solve_templates' tolerance_mm)
        return _solve_at(ctx, poses, frames, xy, noise, d, model, sigma, reject=False, tail=False, med=med,
                         triangulation=tri, tolerance_mm=1e-5)[0].cost

    grid = np.arange(-span, span + 1e-9, 0.5)
    costs = np.array([cost(d) for d in grid])
    i = int(np.nanargmin(costs))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    g = (np.sqrt(5) - 1) / 2
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fd = cost(c), cost(d)
    for _ in range(12):
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - g * (hi - lo)
            fc = cost(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + g * (hi - lo)
            fd = cost(d)
    best = (lo + hi) / 2
    c0 = costs[np.argmin(np.abs(grid))]
    keep = np.isfinite(c0) and c0 - min(fc, fd) > 4.0
    return (float(best) if keep else 0.0), {"grid": grid.tolist(), "chi2": costs.tolist(),
                                            "chi2_at_0": float(c0), "chi2_best": float(min(fc, fd))}


def step_template(ctx: Context, store=None, poses=None, sigma_click_px=None, time_offset="auto",
                  model: str = "auto", max_uncertainty_mm: float | None = None,
                  good_uncertainty_mm: float | None = None, body_prior: bool | None = None) -> dict:
    """Solve every bird's keypoint template from the clicks; write reference + native files.

    ``time_offset``: "auto" (estimate from the clicks, see :func:`estimate_time_offset`),
    "none" (0), or a number of mo-cap frames. The offset and sync model go to
    ``Data/T.timing.json`` and are used by :func:`step_propagate`.
    ``max_uncertainty_mm`` / ``good_uncertainty_mm``: refuse and good levels
    (default :class:`~pop3d.pipeline.template.TemplateLevels`, from the error budget).
    ``body_prior``: combine each keypoint with the session's other birds (default
    :data:`~pop3d.pipeline.template_prior.BODY_PLAN_PRIOR`, :mod:`pop3d.pipeline.template_prior`).
    Every keypoint's status goes to ``Data/T.template_status.csv``; the summary has
    it per bird, and ``empty`` says why when no keypoint at all is placed.
    """
    store = store or load_annotations(ctx)
    poses = poses or load_poses(ctx)
    sp = ctx.seq.species
    frames, xy, _ = store.arrays()
    if len(frames) == 0:
        raise Pop3dError("no annotated frames")
    noise = body_noise(_marker_array(ctx), poses.residual, poses.n_markers)
    med = _median_residual(poses)
    tri = _triangulation(ctx, xy)  # clicks only: the same at every offset
    if time_offset == "auto":
        sigma = sigma_click_px or click_noise_px(tri[0])  # the noise the solve at offset 0 would estimate
        offset, curve = estimate_time_offset(ctx, poses, frames, xy, noise, model, sigma, med=med, tri=tri)
    else:
        offset, curve = (0.0 if time_offset in (None, "none") else float(time_offset)), {}
    levels = _levels(max_uncertainty_mm, good_uncertainty_mm)
    sol, vp, suspect = _solve_at(ctx, poses, frames, xy, noise, offset, model, sigma_click_px, levels=levels,
                                 med=med, curve=curve, triangulation=tri, body_prior=body_prior)
    timing = {"model": model, "offset_mocap_frames": offset, "nominal_ratio": ctx._ratio, "search": curve}
    no_pose = ~np.isfinite(vp.t[..., 0]) & ~suspect
    problems = list(sol.problems) + [p for p in vp.problems if p.startswith("sync")]
    for f, b, j in zip(*np.nonzero(suspect)):
        problems.append(f"frame {frames[f]}: pose of {ctx.seq.birds[b]}_{poses.bodies[j]} is suspect (marker fit "
                        f"residual {vp.residual[f, b, j]:.2f} mm, > 5x its median): its clicks are unused")
    for f, b, j in zip(*np.nonzero(no_pose)):
        problems.append(f"frame {frames[f]}: no pose for {ctx.seq.birds[b]}_{poses.bodies[j]} "
                        "(markers missing or outside the flashes); its clicks are unused")
    prov = ctx.ws.provenance("template", {"sigma_click_px": sol.sigma_click_px, "frames": frames.tolist(),
                                         "time_offset_mocap_frames": offset, "sync_model": model,
                                         "levels": levels.to_dict()})
    # every bird's template files, the status table and the timing are one set (the workspace's writer)
    ctx.ws.write_templates(sol, ctx.seq.birds, list(sp.keypoint_names), timing, prov)
    unc = np.where(sol.placed, sol.uncertainty_mm, np.nan)
    names = list(sp.keypoint_names)
    placed = int(sol.placed.sum())
    return {"frames": frames.tolist(), "sigma_click_px": sol.sigma_click_px, "time_offset_mocap_frames": offset,
            "placed": placed, "keypoints": int(sol.points[..., 0].size), "levels": levels.to_dict(),
            "uncertainty_mm": {bird: {k: (None if not np.isfinite(unc[b, i]) else round(float(unc[b, i]), 3))
                                      for i, k in enumerate(names)} for b, bird in enumerate(ctx.seq.birds)},
            "n_views_frames": {bird: {k: [int(sol.n_obs[b, i]), int(sol.n_frames[b, i])] for i, k in enumerate(names)}
                               for b, bird in enumerate(ctx.seq.birds)},
            "per_bird": _bird_status(ctx.seq.birds, names, sol),
            "empty": None if placed else _why_empty(sol),
            "disagreeing": sol.disagreeing, "problems": problems}


def _levels(max_uncertainty_mm, good_uncertainty_mm) -> TemplateLevels:
    d = TemplateLevels()
    refuse = d.refuse_mm if max_uncertainty_mm is None else float(max_uncertainty_mm)
    good = min(d.good_mm, refuse) if good_uncertainty_mm is None else float(good_uncertainty_mm)
    return dataclasses.replace(d, good_mm=good, refuse_mm=refuse)


def _bird_status(birds, names, sol) -> dict:
    """Per bird: counts of good / uncertain / refused / not clicked keypoints, and each one's status and reason."""
    out = {}
    for b, bird in enumerate(birds):
        st = sol.status[b]
        clicked = sol.n_clicks[b] > 0
        out[bird] = {"placed": int(sol.placed[b].sum()), GOOD: int((st == GOOD).sum()),
                     UNCERTAIN: int((st == UNCERTAIN).sum()), REFUSED: int(((st == REFUSED) & clicked).sum()),
                     "not_clicked": int((~clicked).sum()),
                     "keypoints": {k: {"status": str(st[i]), "reason": str(sol.reason[b, i]),
                                       "uncertainty_mm": (None if not np.isfinite(sol.uncertainty_mm[b, i])
                                                          else round(float(sol.uncertainty_mm[b, i]), 3)),
                                       "n_views": int(sol.n_obs[b, i])} for i, k in enumerate(names)}}
    return out


def _why_empty(sol) -> str:
    """One line: why no keypoint of any bird was placed (the reasons, most frequent first)."""
    clicked = sol.n_clicks > 0
    if not clicked.any():
        return "no keypoint placed: the annotations have no click on any keypoint"
    reasons: dict = {}
    for r in sol.reason[clicked]:
        key = r.split(" (")[0] if r.startswith("uncertainty") else r
        key = f"uncertainty above the refuse level {sol.levels.refuse_mm:.2f} mm" if key.startswith("uncertainty") else key
        reasons[key] = reasons.get(key, 0) + 1
    parts = ", ".join(f"{n} {why}" for why, n in sorted(reasons.items(), key=lambda kv: -kv[1]))
    return (f"no keypoint placed ({int(clicked.sum())} clicked keypoints refused: {parts}); "
            "click more frames or views (see Data/*.template_status.csv)")


def keypoint_templates(ctx: Context, folder=None) -> dict:
    """Each bird's keypoint template: ``folder`` (another sequence of the same bird-day) or the workspace."""
    out = {}
    for bird in ctx.seq.birds:
        out[bird] = ctx.ws.read_template(bird, folder)
        if out[bird] is None:
            where = folder if folder is not None else ctx.ws.root / "Data"
            raise Pop3dError(f"no keypoint template for bird {bird} in {where} "
                             "(run `pop3d template`, or pass --templates DIR of the same bird-day)")
    return out


# ----- propagation -------------------------------------------------------------------------
def step_propagate(ctx: Context, poses=None, templates_dir=None, clamp: bool = False, write_csv: bool = True,
                   progress=None, keep_suspect: bool = False, offset: float | None = None) -> dict:
    """Propagate to every video frame and camera; write ``Annotation/`` CSVs and the npz.

    Mo-cap fits with a residual above 5x their body's median (swaps, displaced
    markers) are dropped (NaN) unless ``keep_suspect``: a wrong pose would give
    wrong points for every keypoint of that body. ``offset`` (mo-cap frames)
    overrides the time offset of ``Data/T.timing.json``.
    """
    poses = poses or load_poses(ctx)
    n_suspect = 0
    if not keep_suspect:
        poses, bad = drop_suspect(poses)
        n_suspect = int(bad.sum())
    sp, seq = ctx.seq.species, ctx.seq
    kt = keypoint_templates(ctx, templates_dir)
    bp = body_points(sp, seq.birds, ctx.markers, kt)
    F = ctx.n_frames
    groups: dict = {}
    for ci, s in enumerate(seq.sync):
        groups.setdefault((tuple(s.video_frames.tolist()), tuple(np.asarray(s.mocap_frames).tolist())), []).append(ci)
    C, B, P = len(seq.cameras), len(seq.birds), len(sp.point_names)
    timing = read_timing(ctx)
    if offset is not None:
        timing["offset_mocap_frames"] = float(offset)
    results, p3_per_cam = [], [None] * C
    for cams in groups.values():
        vp = poses_at_video_frames(poses, seq.sync[cams[0]], n_frames=F, model=timing["model"],
                                   offset=timing["offset_mocap_frames"],
                                   nominal_ratio=timing.get("nominal_ratio", ctx._ratio))
        pr = propagate(vp, bp, sp, [seq.cameras[c] for c in cams], clamp=clamp)
        results.append((cams, pr))
        for c in cams:
            p3_per_cam[c] = pr.points3d
    if len(results) == 1 and results[0][0] == list(range(C)):
        prop = results[0][1]  # every camera shares one sync: no copies
    else:
        prop = results[0][1]
        p2, vis, box = np.empty((C, F, B, P, 2)), np.empty((C, F, B, P), bool), np.empty((C, F, B, 4))
        for cams, pr in results:
            p2[cams], vis[cams], box[cams] = pr.points2d, pr.visible, pr.bbox
        prop.points2d, prop.visible, prop.bbox = p2, vis, box
    vis = prop.visible
    names = [c.name for c in seq.cameras]
    written = []
    provenance = ctx.ws.provenance("propagate", {"clamp": clamp, "keep_suspect": keep_suspect, "offset": offset,
                                                 "templates_dir": None if templates_dir is None else str(templates_dir)})
    # the CSVs and the npz are one set: a failure (disk full, read-only) leaves the previous set whole;
    # the npz is written (zlib's CRC and the disk: no GIL) while the CSVs are encoded
    with workspace_lock(ctx.ws.root), commit_set(ctx.ws.root) as files, ThreadPoolExecutor(1) as pool:
        npz_job = pool.submit(ctx.ws.write_propagation, prop, names, provenance, files=files)
        if write_csv:
            written = write_annotation(ctx.ws.annotation_dir(), ctx.trial, names, prop,
                                       points3d_per_cam=p3_per_cam, progress=progress, files=files)
        npz = npz_job.result()
    no_sync = ~np.isfinite(prop.points3d[..., 0]).any((1, 2))
    kp_ok = np.isfinite(prop.points3d[:, :, sp.keypoint_point_index, 0])  # (F, B, K)
    per_bird = {bird: {"keypoints_with_template": int(np.isfinite(bp[b, sp.keypoint_point_index, 0]).sum()),
                       "frames_with_a_keypoint": int(kp_ok[:, b].any(1).sum()),
                       "keypoint_frames": int(kp_ok[:, b].sum())} for b, bird in enumerate(seq.birds)}
    empty = None
    if not kp_ok.any():
        n_tmpl = int(np.isfinite(bp[:, sp.keypoint_point_index, 0]).sum())
        empty = ("the propagation has no finite keypoint: " +
                 ("no bird has a placed keypoint template (see Data/*.template_status.csv)" if n_tmpl == 0 else
                  f"{n_tmpl} keypoint templates but no frame has a pose of their body "
                  f"({int(no_sync.sum())} of {F} frames without any pose)"))
    return {"frames": F, "birds": B, "cameras": C, "files": [str(p) for p in written + [npz]],
            "frames_without_any_pose": int(no_sync.sum()), "visible_fraction": float(vis.mean()),
            "sync_groups": len(groups), "time_offset_mocap_frames": timing["offset_mocap_frames"],
            "suspect_mocap_fits_dropped": n_suspect, "per_bird": per_bird, "empty": empty}
