"""The recording wizard's background jobs: generators run by :class:`app.job_runner.JobRunner` in a worker thread.

Each yields ``(fraction done, text)`` and returns what its page shows; no widgets here.
They run the same functions as the ``pop3d calibrate``, ``pop3d assemble`` (sync step)
and ``pop3d mocap`` commands.
"""

from __future__ import annotations

from collections.abc import Generator
from pathlib import Path

import cv2

from pop3d.assemble.steps import Limits, mocap_flashes, mocap_step, sync_step
from pop3d.calib import charuco, ledsync
from pop3d.mocap.assign import assign_markers, build_templates, to_raw_tracking
from pop3d.mocap.importers import read_mocap
from pop3d.mocap.swaps import repair_swaps
from pop3d.io.pipeline_files import write_marker_template, write_raw_tracking

__all__ = ["intrinsics_job", "sync_job", "import_job"]

_GALLERY = 6  # detections shown per camera
_THUMB_PX = 160  # gallery thumbnail width


def intrinsics_job(sources, spec: charuco.BoardSpec, step: int, names) -> Generator[tuple[float, str], None, dict]:
    """Board detection in every ``step``-th image of each source, then the calibration of each camera.

    Returns
    -------
    dict
        ``{camera name: {"result": IntrinsicsResult, "gallery": [(image name, (h, 160) uint8 thumbnail,
        (N, 2) corners in thumbnail OpenCV px)], "n_detections": int}}``.
    """
    out = {}
    for i, (src, name) in enumerate(zip(sources, names)):
        dets: list = []
        gallery: list = []
        size = None
        detector = cv2.aruco.CharucoDetector(spec.board())
        for name_i, gray, size in charuco.iter_images(src, step):  # noqa: B007 (size: the last image's, used below)
            d = charuco.detect_board(gray, spec, name_i, detector)
            if d is not None:
                dets.append(d)
                if len(gallery) < _GALLERY:
                    gallery.append((name_i, *_thumbnail(gray, d.corners_px)))
            yield (i + 0.5) / len(sources), f"{name}: {len(dets)} boards found"
        res = charuco.calibrate_intrinsics(dets, spec, size)
        out[name] = {"result": res, "gallery": gallery, "n_detections": len(dets)}
    return out


def _thumbnail(gray, corners_px):
    """A thumbnail ``_THUMB_PX`` wide of ``gray`` and the (N, 2) OpenCV px corners scaled onto it."""
    s = _THUMB_PX / gray.shape[1]
    thumb = cv2.resize(gray, (_THUMB_PX, max(int(gray.shape[0] * s), 1)), interpolation=cv2.INTER_AREA)
    return thumb, (corners_px + 0.5) * s - 0.5


def sync_job(video, box, mocap_path, sync_object, species, name: str,
             threshold: float = 30.0) -> Generator[tuple[float, str], None, dict]:
    """The sync step of ``pop3d assemble`` on one video (mo-cap flashes on its period, the LED found
    when ``box`` is ``"auto"``), with what the sync plot needs."""
    yield 0.1, "reading the mo-cap"
    mi, _ = mocap_step(mocap_path, species, Limits(), sync_object or None)
    yield 0.3, "the LED in the video"
    res, signal, rep = sync_step(video, name, mi, box, Limits(), threshold)
    count = ledsync.mocap_marker_count(mi.mocap.points[:, mi.sync_columns])
    return {"result": res, "report": rep, "signal": signal, "v_on": ledsync.detect_video_flashes(signal, threshold),
            "count": count, "frames": mi.mocap.frames, "m_on": mocap_flashes(mi)[0]}


def import_job(mocap_path, species, out_folder) -> Generator[tuple[float, str], None, dict]:
    """Mo-cap import: markers assigned to birds, label swaps repaired, raw tracking and ``<bird>.mp`` written."""
    yield 0.1, "reading the mo-cap"
    mocap = read_mocap(mocap_path)
    assignment = assign_markers(mocap.labels, species)
    yield 0.4, "repairing label swaps"
    fixed, events, stats = repair_swaps(mocap, assignment)
    out = Path(out_folder)
    written = [write_raw_tracking(out / "Raw3DTrackingData.csv", to_raw_tracking(fixed, assignment))]
    yield 0.8, "marker templates"
    for bird, tmpl in build_templates(fixed, assignment).items():
        if tmpl:
            written.append(write_marker_template(out / f"{bird}.mp", bird, tmpl))
    return {"birds": list(assignment.birds), "events": events, "written": [str(p) for p in written],
            "unassigned": list(assignment.unassigned)}
