"""Keypoint template files: the native ``<bird>.template.json`` and ``<trial>.template_status.csv``.

* ``Data/<bird>.template.json``: every keypoint of one bird with its ``status``
  (``good`` | ``uncertain`` | ``refused``, :class:`pop3d.pipeline.template.TemplateLevels`)
  and ``reason``; placed ones with point (body mm), covariance (mm^2), uncertainty,
  views, frames and RMS residual; refused ones with ``xyz_mm: null``.
* ``Data/<trial>.template_status.csv``: one row per bird and keypoint, columns
  :data:`STATUS_COLUMNS`; export reads it to leave out
  uncertain keypoints on request.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..errors import FormatError

__all__ = ["write_template_json", "read_template_json", "write_template_status", "read_template_status",
           "GOOD", "UNCERTAIN", "REFUSED", "STATUS_COLUMNS"]

GOOD, UNCERTAIN, REFUSED = "good", "uncertain", "refused"
#: columns of ``Data/<trial>.template_status.csv`` (read by export to leave out uncertain keypoints)
STATUS_COLUMNS = ("bird", "keypoint", "status", "uncertainty_mm", "n_views", "reason")


def _num(v, nd=4):
    return round(float(v), nd) if np.isfinite(v) else None


def write_template_json(path, bird: str, keypoints, sol, b: int, provenance=None, files=None) -> Path:
    """Native template file of one bird: every keypoint with its status and reason.

    Placed keypoints (``good`` / ``uncertain``) carry the point, covariance,
    uncertainty, views, frames and RMS residual; ``refused`` ones have
    ``xyz_mm: null`` and say why. With the body-plan prior
    (:mod:`pop3d.pipeline.template_prior`) the file has ``body_prior`` (its rule and spread)
    and each keypoint that used it a ``prior`` (mean, sd and covariance, body mm).
    """
    entries = {}
    for k, name in enumerate(keypoints):
        st = sol.status[b, k] if sol.status is not None else (GOOD if sol.placed[b, k] else REFUSED)
        e = {"status": str(st), "reason": str(sol.reason[b, k]) if sol.reason is not None else "",
             "uncertainty_mm": _num(sol.uncertainty_mm[b, k]), "n_views": int(sol.n_obs[b, k]),
             "n_frames": int(sol.n_frames[b, k]),
             "p_beyond": None if sol.p_beyond is None else _num(sol.p_beyond[b, k], 6)}
        if st != REFUSED:
            e.update({"xyz_mm": sol.points[b, k].tolist(), "cov_mm2": sol.cov[b, k].tolist(),
                      "rms_px": float(sol.rms_px[b, k])})
        else:
            e.update({"xyz_mm": None, "cov_mm2": None})
        m = b * len(keypoints) + k
        if sol.prior is not None and sol.prior.used[m]:  # the other birds' prior this keypoint was combined with
            e["prior"] = {"mean_mm": [_num(v) for v in sol.prior.mean[m]],
                          "sd_mm": [_num(v) for v in np.sqrt(np.diag(sol.prior.cov[m]))],
                          "cov_mm2": sol.prior.cov[m].tolist()}
        entries[name] = e
    doc = {"format": "pop3d-keypoint-template", "version": 2, "bird": bird, "units": "mm, body frame",
           "sigma_click_px": sol.sigma_click_px, "offset_sd_mocap_frames": _num(getattr(sol, "offset_sd_frames", np.nan)),
           "levels": sol.levels.to_dict(), "keypoints": entries,
           "disagreeing": [d for d in sol.disagreeing if d["bird"] == bird], "provenance": provenance or {}}
    if sol.prior is not None:
        doc["body_prior"] = sol.prior.to_dict()
    text = json.dumps(doc, indent=1) + "\n"
    return files.write_text(path, text) if files is not None else write_text(path, text)


def read_template_json(path, with_status: bool = False) -> dict:
    """Keypoint name -> (3,) body mm of the placed keypoints of a native template file.

    ``with_status``: also return {name: status} (``good`` / ``uncertain`` / ``refused``).
    Files of version 1 (no status) count every listed keypoint as good.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        pts, status = {}, {}
        for k, v in doc["keypoints"].items():
            status[k] = str(v.get("status", GOOD))
            if v.get("xyz_mm") is not None and status[k] != REFUSED:
                xyz = np.asarray(v["xyz_mm"], np.float64)
                if xyz.shape != (3,):
                    raise ValueError(f"keypoint {k}: xyz_mm must have 3 values")
                pts[k] = xyz
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise FormatError(path, f"not a pop3d keypoint template ({exc})") from None
    return (pts, status) if with_status else pts


def write_template_status(path, birds, keypoints, sol, files=None) -> Path:
    """``Data/<trial>.template_status.csv``: one row per bird and keypoint (:data:`STATUS_COLUMNS`).

    ``uncertainty_mm`` is empty where none could be computed; ``n_views`` counts
    the clicks used in the final solve.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(STATUS_COLUMNS)
    for b, bird in enumerate(birds):
        for k, name in enumerate(keypoints):
            u = sol.uncertainty_mm[b, k]
            w.writerow([bird, name, sol.status[b, k], f"{u:.4f}" if np.isfinite(u) else "",
                        int(sol.n_obs[b, k]), sol.reason[b, k]])
    return files.write_text(path, buf.getvalue()) if files is not None else write_text(path, buf.getvalue())


def read_template_status(path) -> dict:
    """(bird, keypoint) -> {status, uncertainty_mm (float or NaN), n_views, reason} of a status file."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(path, f"cannot read ({exc})") from None
    if not rows or tuple(rows[0]) != STATUS_COLUMNS:
        raise FormatError(path, f"header must be {','.join(STATUS_COLUMNS)}", line=1)
    out = {}
    for i, row in enumerate(rows[1:], 2):
        if len(row) != len(STATUS_COLUMNS):
            raise FormatError(path, f"expected {len(STATUS_COLUMNS)} fields, got {len(row)}", line=i)
        bird, kp, st, u, nv, why = row
        if st not in (GOOD, UNCERTAIN, REFUSED):
            raise FormatError(path, f"status must be good, uncertain or refused, got {st!r}", line=i,
                              column="status")
        try:
            out[(bird, kp)] = {"status": st, "uncertainty_mm": float(u) if u else float("nan"),
                               "n_views": int(nv), "reason": why}
        except ValueError as exc:
            raise FormatError(path, str(exc), line=i) from None
    return out
