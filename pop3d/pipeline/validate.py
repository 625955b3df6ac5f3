"""Compare pipeline results with a synthetic sequence's ``GroundTruth/`` (``pop3d validate``).

Metrics (all on the workspace outputs):

* ``template``: per keypoint, the RMSE over birds of the solved body-frame point vs
  the true template (mm), and the share of keypoints whose true point lies in the
  solver's 90% uncertainty ellipsoid;
* ``propagation``: 2D RMSE (px) per camera and keypoint against the true 2D, over
  points that both have; 3D RMSE (mm) per keypoint; counted separately on frames
  without an injected pose fault (``corrupted_pose`` / ``label_swap`` in
  ``GroundTruth/faults.csv``; dropouts count as clean) and on all frames;
* ``poses``: rotation (deg) and translation (mm) RMS error per body at the mo-cap
  frames, against the truth, and the same for an exact least-squares fit of the
  *true* marker template to the same noisy markers (ratio <= 1.2 is the target);
  frames with injected faults are left out.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..errors import Pop3dError
from ..geometry import rotation_angle
from ..io.pipeline_files import raw_tracking_path, read_raw_tracking
from .kabsch import kabsch
from .poses import marker_labels
from .simulate import read_truth_points
from .steps import load_poses
from .template import CHI2_3_90

__all__ = ["validate"]


def _rms(x, axis=None):
    x = np.asarray(x, np.float64)
    with np.errstate(invalid="ignore"):
        n = np.isfinite(x).sum(axis)
        return np.sqrt(np.nansum(x**2, axis) / np.where(n > 0, n, np.nan))


def _gt_templates(seq):
    p = Path(seq.path) / "GroundTruth" / "templates.json"
    if not p.exists():
        raise Pop3dError(f"{p}: missing (not a pop3d synthetic sequence?)")
    return json.loads(p.read_text())


def _template_errors(ctx, gt):
    """(B, K) error (mm), inside-90%-ellipsoid flag, uncertainty (mm) and status of every keypoint template."""
    sp, seq = ctx.seq.species, ctx.seq
    K = len(sp.keypoint_names)
    err, inside, unc = (np.full((len(seq.birds), K), np.nan) for _ in range(3))
    status = np.full((len(seq.birds), K), "refused", dtype=object)
    for b, bird in enumerate(seq.birds):
        doc = ctx.ws.read_template_doc(bird)
        if doc is None:
            continue
        doc = doc["keypoints"]
        for k, kp in enumerate(sp.keypoints):
            e = doc.get(kp.name)
            if not e or e.get("xyz_mm") is None:
                continue
            true = np.asarray(gt[bird]["bodies"][kp.body][kp.name])
            d = np.asarray(e["xyz_mm"]) - true
            cov = np.asarray(e["cov_mm2"])
            err[b, k] = np.linalg.norm(d)
            unc[b, k] = e["uncertainty_mm"]
            status[b, k] = e.get("status", "good")
            inside[b, k] = float(d @ np.linalg.solve(cov, d) <= CHI2_3_90)
    return err, inside, unc, status


def _template_metrics(ctx, gt):
    sp = ctx.seq.species
    err, inside, unc, status = _template_errors(ctx, gt)
    rm = _rms(err, axis=0)
    good = np.where(status == "good", err, np.nan)

    def r(v):
        return None if not np.isfinite(v) else round(float(v), 3)

    return {"rmse_mm": {n: r(v) for n, v in zip(sp.keypoint_names, rm)},
            "rmse_mm_max": None if not np.isfinite(rm).any() else r(np.nanmax(rm)),
            "rmse_mm_good": r(_rms(good)) if np.isfinite(good).any() else None,
            "error_mm_median": r(np.nanmedian(err)) if np.isfinite(err).any() else None,
            "error_mm_max": r(np.nanmax(err)) if np.isfinite(err).any() else None,
            "coverage90": None if not np.isfinite(inside).any() else r(np.nanmean(inside)),
            "uncertainty_mm_mean": None if not np.isfinite(unc).any() else r(np.nanmean(unc)),
            "placed": int(np.isfinite(err).sum()), "good": int((status == "good").sum()),
            "uncertain": int((status == "uncertain").sum()), "keypoints": int(err.size)}


def _fault_frames(seq, F):
    p = Path(seq.path) / "GroundTruth" / "faults.csv"
    bad = np.zeros((F, len(seq.birds)), bool)
    if p.exists():
        with p.open() as fh:
            for row in csv.DictReader(fh):
                if row.get("kind") in ("corrupted_pose", "label_swap") and row["bird"] in seq.birds and int(row["frame"]) < F:
                    bad[int(row["frame"]), seq.birds.index(row["bird"])] = True
    return bad


def _propagation_metrics(ctx):
    seq, sp = ctx.seq, ctx.seq.species
    prop, _ = ctx.ws.read_propagation_arrays()
    if prop is None:
        raise Pop3dError(f"{ctx.ws.propagation_path}: missing; run `pop3d propagate` first")
    t2 = read_truth_points(seq, "2d")
    t3 = read_truth_points(seq, "3d")
    F = min(prop.points3d.shape[0], t3.shape[0])
    clean = ~_fault_frames(seq, F)
    kp = sp.keypoint_point_index
    e3 = np.linalg.norm(prop.points3d[:F] - t3[:F], axis=-1)  # (F, B, P)
    e2 = np.linalg.norm(prop.points2d[:, :F] - t2[:, :F], axis=-1)  # (C, F, B, P)
    e3c = np.where(clean[..., None], e3, np.nan)
    e2c = np.where(clean[None, ..., None], e2, np.nan)
    out = {"frames": F, "clean_frames_fraction": round(float(clean.mean()), 4)}
    for tag, a3, a2 in (("clean", e3c, e2c), ("all", e3, e2)):
        out[f"rmse_3d_mm_{tag}"] = round(float(_rms(a3[..., kp])), 3)
        out[f"rmse_2d_px_{tag}"] = round(float(_rms(a2[..., kp])), 3)
        out[f"rmse_3d_mm_markers_{tag}"] = round(float(_rms(np.delete(a3, kp, axis=-1))), 3)
    r3 = _rms(e3c[..., kp].reshape(-1, len(kp)), axis=0)
    r2 = _rms(e2c[..., kp].transpose(0, 1, 2, 3).reshape(-1, len(kp)), axis=0)
    out["rmse_3d_mm_per_keypoint"] = {n: round(float(v), 3) for n, v in zip(sp.keypoint_names, r3)}
    out["rmse_2d_px_per_keypoint"] = {n: round(float(v), 3) for n, v in zip(sp.keypoint_names, r2)}
    out["rmse_2d_px_per_camera"] = {c.name: round(float(_rms(e2c[ci][..., kp])), 3) for ci, c in enumerate(seq.cameras)}
    both = np.isfinite(prop.points2d[:, :F, :, kp, 0]) & np.isfinite(t2[:, :F, :, kp, 0])
    out["visible_agreement"] = round(float((np.isfinite(prop.points2d[:, :F, :, kp, 0]) ==
                                            np.isfinite(t2[:, :F, :, kp, 0])).mean()), 4)
    out["compared_2d_points"] = int(both.sum())
    return out


def _pose_metrics(ctx, gt_templates):
    seq, sp = ctx.seq, ctx.seq.species
    gtp = Path(seq.path) / "GroundTruth" / "poses.npz"
    with np.load(gtp, allow_pickle=False) as z:
        Rm, tm, mf = z["R_mocap"], z["t_mocap"], z["mocap_frames"]
    poses = load_poses(ctx)
    mocap = read_raw_tracking(raw_tracking_path(seq.path))
    rows = {int(f): i for i, f in enumerate(poses.frames)}
    idx = np.array([rows.get(int(f), -1) for f in mf])
    ok = idx >= 0
    bad_m = _mocap_fault_rows(seq, mf)
    out = {}
    for b, bird in enumerate(seq.birds):
        for j, body in enumerate(sp.bodies):
            R_est, t_est = poses.R[idx[ok], b, j], poses.t[idx[ok], b, j]
            R_true, t_true = Rm[ok, b, j], tm[ok, b, j]
            tmpl = np.array([gt_templates[bird]["bodies"][body.prefix][m] for m in body.markers])
            labels = [marker_labels(mocap.labels, bird, m) for m in body.markers]
            meas = mocap.select([lab or "" for lab in labels])
            mrow = {int(f): i for i, f in enumerate(mocap.frames)}
            meas = meas[[mrow.get(int(f), 0) for f in mf[ok]]]
            ref = kabsch(tmpl, meas)
            keep = ~bad_m[ok, b, j] & np.isfinite(t_est[:, 0]) & ref.ok
            ang = np.degrees(rotation_angle(R_est[keep], R_true[keep]))
            ang_ref = np.degrees(rotation_angle(ref.R[keep], R_true[keep]))
            tr = np.linalg.norm(t_est[keep] - t_true[keep], axis=-1)
            tr_ref = np.linalg.norm(ref.t[keep] - t_true[keep], axis=-1)
            out[f"{bird}_{body.prefix}"] = {
                "frames": int(keep.sum()), "rot_deg_rms": round(float(_rms(ang)), 4),
                "trans_mm_rms": round(float(_rms(tr)), 4), "rot_ratio_vs_exact_fit": round(float(_rms(ang) / _rms(ang_ref)), 4),
                "trans_ratio_vs_exact_fit": round(float(_rms(tr) / _rms(tr_ref)), 4)}
    ratios = [v["rot_ratio_vs_exact_fit"] for v in out.values()] + [v["trans_ratio_vs_exact_fit"] for v in out.values()]
    return {"bodies": out, "worst_ratio": round(float(np.nanmax(ratios)), 4) if ratios else None}


def _mocap_fault_rows(seq, mf):
    p = Path(seq.path) / "GroundTruth" / "mocap_faults.csv"
    bad = np.zeros((len(mf), len(seq.birds), len(seq.species.bodies)), bool)
    if p.exists():
        pos = {int(f): i for i, f in enumerate(mf)}
        prefixes = [b.prefix for b in seq.species.bodies]
        with p.open() as fh:
            for row in csv.DictReader(fh):
                f = pos.get(int(row["mocap_frame"]))
                if f is not None and row["bird"] in seq.birds and row["body_part"] in prefixes:
                    bad[f, seq.birds.index(row["bird"]), prefixes.index(row["body_part"])] = True
    return bad


def validate(ctx) -> dict:
    """All metrics as a JSON-friendly dict (sections present only when their inputs exist)."""
    gt = _gt_templates(ctx.seq)
    out = {"sequence": ctx.seq.name, "template": _template_metrics(ctx, gt)}
    try:
        out["propagation"] = _propagation_metrics(ctx)
    except Pop3dError as exc:
        out["propagation"] = {"error": str(exc)}
    out["poses"] = _pose_metrics(ctx, gt)
    return out
