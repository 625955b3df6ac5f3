"""Write a synthetic session: the published layout, pipeline side files, predictions
and the ``GroundTruth/`` folder. Every file goes through the core writers
(``pop3d.io``) or ``pop3d.atomic``.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..atomic import atomic_write, write_text
from ..io.calibration import write_sidecar
from ..io.csvtable import write_table
from ..io.dataset import write_sequence
from ..io.layout import columns_2d, columns_3d, columns_bbox, sequence_files, workspace_dir
from ..io.pipeline_files import (marker_template_path, raw_tracking_path, write_custom_features, write_marker_template,
                                 write_raw_tracking)
from ..names import check_name
from ..sequence import Sequence
from ..species import write_species
from ..sync import SyncMap
from .detector import write_dlc_csv

__all__ = ["write_published", "write_side_files", "write_predictions", "write_ground_truth",
           "video_fault_table", "FAULTS_CSV_COLUMNS"]

FAULTS_CSV_COLUMNS = ["frame", "bird", "body_part", "kind", "mocap_frame", "mode", "marker",
                      "other_marker", "size_mm", "size_deg", "event"]


def write_published(root: Path, trial: str, species, birds, cams, ann, clocks, metadata) -> Path:
    """The published files (metadata row, CalibrationInfo, Annotation); returns the sequence dir."""
    v, m = clocks.sync_arrays()
    sync = SyncMap(v, m)
    seq = Sequence(trial, root, species, list(birds), list(cams), ann.points3d, ann.points2d, ann.bbox,
                   None, [sync] * len(cams), [ann.points3d.shape[0]] * len(cams), [], dict(metadata))
    seq_dir = write_sequence(seq, root)
    write_species(species, workspace_dir(seq_dir) / "species.toml")
    write_sidecar(seq_dir, {"species_file": "species.toml", "synthetic": True})
    return seq_dir


def write_side_files(seq_dir: Path, species, templates, mocap) -> None:
    """The reference data folder (:func:`pop3d.io.layout.mocap_data_dir`): Raw3DTrackingData.csv,
    ``<bird>.mp``, and the reference keypoint templates ``<bird>.customFeatures.txt`` (written by the
    reference format's writer, as the published dataset holds them)."""
    write_raw_tracking(raw_tracking_path(seq_dir), mocap)
    data = workspace_dir(seq_dir) / "Data"
    for tp in templates:
        markers, kps = {}, {}
        for k, body in enumerate(species.bodies):
            nm = len(body.markers)
            pts = tp.body_points[k]
            markers.update({name: pts[i] for i, name in enumerate(body.markers)})
            names = [kp.name for kp in species.keypoints if kp.body == body.prefix]
            kps.update({name: pts[nm + i] for i, name in enumerate(names)})
        write_marker_template(marker_template_path(seq_dir, tp.bird_id), tp.bird_id, markers)
        bird = check_name(tp.bird_id, "bird")
        write_custom_features(data / f"{bird}.customFeatures.txt", bird, kps)


def write_predictions(seq_dir: Path, trial: str, cams, species, birds, det) -> None:
    """``Predictions/T-CamN-DLC.csv`` for every camera."""
    for c, cam in enumerate(cams):
        write_dlc_csv(seq_dir / "Predictions" / f"{trial}-{cam.name}-DLC.csv", det.xy[c],
                      det.likelihood[c], birds, species.keypoint_names)


def video_fault_table(mocap_faults: pd.DataFrame, ref_frames: np.ndarray) -> pd.DataFrame:
    """faults.csv rows: every video frame whose reference mo-cap frame carries a fault.

    Parameters
    ----------
    mocap_faults : DataFrame with a ``mocap_frame`` column (file frame numbers).
    ref_frames : (F,) int, mo-cap frame used for each video frame.
    """
    frames = pd.DataFrame({"frame": np.arange(ref_frames.size), "mocap_frame": ref_frames})
    out = frames.merge(mocap_faults, on="mocap_frame", how="inner")
    return out[FAULTS_CSV_COLUMNS].sort_values(["frame", "bird", "body_part", "marker"], kind="stable")


def _csv(path: Path, df: pd.DataFrame) -> None:
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.4f", lineterminator="\n")
    write_text(path, buf.getvalue())


def _npz(path: Path, **arrays) -> None:
    with atomic_write(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def write_ground_truth(seq_dir: Path, trial: str, species, birds, cams, truth, poses_v, poses_m,
                       clocks, templates, vis, det, mocap_faults, ref_frames, params: dict) -> Path:
    """Write ``GroundTruth/`` (see docs/synthetic.md); returns the folder."""
    gt = seq_dir / "GroundTruth"
    F = truth.points3d.shape[0]
    frames = np.arange(F)
    pts = species.point_names
    c2, c3, cb = columns_2d(birds, pts), columns_3d(birds, pts), columns_bbox(birds)
    for c, cam in enumerate(cams):
        f = sequence_files(gt, trial, cam.name)
        v2 = truth.points2d[c].reshape(F, -1)
        write_table(f["keypoint2d"], frames, c2, v2, "%.6f")
        write_table(f["keypoint2d_filtered"], frames, c2, v2, "%.6f")
        write_table(f["keypoint3d"], frames, c3, truth.points3d.reshape(F, -1), "%.6f")
        write_table(f["bbox"], frames, cb, truth.bbox[c].reshape(F, -1), "%.6f")
    _csv(gt / "faults.csv", video_fault_table(mocap_faults, ref_frames))
    _csv(gt / "mocap_faults.csv", mocap_faults)
    prefixes = np.array([b.prefix for b in species.bodies])
    _npz(gt / "poses.npz", R_video=poses_v[0], t_video=poses_v[1], video_times=clocks.video_times(),
         R_mocap=poses_m[0], t_mocap=poses_m[1], mocap_times=clocks.mocap_times(),
         mocap_frames=clocks.mocap_frames(), reference_mocap_frames=ref_frames,
         birds=np.array(birds), bodies=prefixes)
    kp = species.keypoint_point_index
    in_image = np.all(np.isfinite(truth.points2d), axis=-1)
    _npz(gt / "visibility.npz", visibility=vis[:, :, :, kp], visibility_points=vis, in_image=in_image,
         cameras=np.array([c.name for c in cams]), birds=np.array(birds),
         point_names=np.array(pts), keypoint_names=np.array(species.keypoint_names))
    _npz(gt / "predictions_truth.npz", gross=det.gross, sigma_px=det.sigma,
         keypoint_names=np.array(species.keypoint_names))
    tmpl = {tp.bird_id: {"scale": tp.scale, "bodies": {
        body.prefix: {name: [float(v) for v in tp.body_points[k][i]]
                      for i, name in enumerate(species.point_names[j] for j in species.body_point_index(k))}
        for k, body in enumerate(species.bodies)}} for tp in templates}
    write_text(gt / "templates.json", json.dumps(tmpl, indent=1) + "\n")
    write_text(gt / "truth.json", json.dumps(params, indent=1, default=_json_default) + "\n")
    return gt


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)
