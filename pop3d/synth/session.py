"""Orchestration: simulate every part of a session, then write it."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.layout import sequence_files, trial_name
from .annotate import published_annotation, true_annotation
from .birds import body_roles, make_bird_ids, make_templates
from .detector import REF_LENGTH_PX, simulate_detector
from .mocap import SyncBox, simulate_mocap
from .motion import simulate_motion
from .rig import ARENA, make_rig
from .scene import MARKER_RADIUS, VIS_TOL_MM, bird_primitives, session_visibility, visibility
from .timing import make_clocks, reference_mocap_frames
from .writer import write_ground_truth, write_predictions, write_published, write_side_files

__all__ = ["Session", "simulate", "write"]


@dataclass
class Session:
    """Everything simulated for one sequence (arrays documented where they are made)."""

    species: object
    trial: str
    date: str
    templates: list
    roles: list
    cams: list
    clocks: object
    box: SyncBox
    poses_video: tuple
    poses_mocap: tuple
    mocap: object
    published: object
    truth: object
    prims: object  # None when not kept (no video to render)
    visible: np.ndarray
    detections: object
    ref_frames: np.ndarray
    metadata: dict
    timings: dict = field(default_factory=dict)

    @property
    def birds(self) -> list[str]:
        """(B,) bird IDs in Subjects order."""
        return [t.bird_id for t in self.templates]


def simulate(sp, n_birds, seconds, size, faults, jitter, sigma_px, rngs, date, sequence,
             keep_prims: bool = True) -> Session:
    """Simulate the rig, birds, clocks, motion, mo-cap, annotations, visibility and detector.

    ``keep_prims``: keep the birds' render primitives (every ellipsoid at every video
    frame, ~0.8 GB at 20 min x 10 birds) in the session; only rendering the videos
    needs them after the visibility, so ``--no-video`` never holds them all: the
    visibility makes them a block of frames at a time (``Session.prims`` None).
    """
    tick = time.perf_counter()
    clocks = make_clocks(seconds, rngs["clocks"])
    cams = make_rig(rngs["rig"], size)
    templates = make_templates(sp, make_bird_ids(n_birds, date, rngs["birds"]), rngs["birds"])
    roles = body_roles(sp)
    box = SyncBox()
    motion = simulate_motion(n_birds, clocks.n_mocap / clocks.mocap_rate + 0.05, rngs["motion"], roles,
                             [t.scale for t in templates], ARENA,
                             obstacles=[(box.center[0], box.center[1], 110.0)])
    poses_v = motion.poses(clocks.video_times())
    poses_m = motion.poses(clocks.mocap_times())
    mocap = simulate_mocap(sp, templates, poses_m, clocks, rngs["mocap"], faults, jitter, box)
    n_bird_markers = sum(len(body.markers) for body in sp.bodies)
    mocap.true_markers = None           # only the measurement needed them
    T = clocks.n_mocap
    measured = mocap.data.points[:, :n_birds * n_bird_markers].reshape(T, n_birds, n_bird_markers, 3)
    published = published_annotation(sp, templates, measured, clocks, cams)
    truth = true_annotation(sp, templates, poses_v, cams)
    if keep_prims:
        prims = bird_primitives(sp, templates, roles, poses_v)
        visible = np.stack([visibility(prims, cam, truth.points3d) for cam in cams])
    else:
        prims, visible = None, session_visibility(sp, templates, roles, poses_v, cams, truth.points3d)
    k_trunk = roles.index("trunk")
    depth = np.stack([cam.to_camera(poses_v[1][:, :, k_trunk])[..., 2] for cam in cams])
    det = simulate_detector(sp, cams, truth.points2d, visible, depth, [t.scale for t in templates],
                            rngs["detector"], sigma_4k=sigma_px)
    trial = trial_name(sequence, n_birds, date)
    meta = {"ViconTrial": f"synthetic_{date}_{sequence:02d}", "SonyVideoName": f"C{sequence:04d}"}
    s = Session(sp, trial, date, templates, roles, cams, clocks, box, poses_v, poses_m, mocap,
                published, truth, prims, visible, det, reference_mocap_frames(clocks), meta)
    s.timings["simulate_s"] = time.perf_counter() - tick
    return s


_JOB: dict = {}


def _init_job(args) -> None:
    _JOB["args"] = args


def _render_camera(i: int) -> dict:
    """Render and encode camera ``i`` of the session in ``_JOB`` (runs in a worker)."""
    import cv2
    from ..progress import progress_bar as tqdm  # only on a terminal

    from .render import CameraRenderer, encode_video

    seq_dir, s, texture, progress = _JOB["args"]
    cv2.setNumThreads(1)
    cam = s.cams[i]
    led = s.clocks.led_fraction()  # lit share of each frame's exposure
    r = CameraRenderer(cam, ARENA, s.box, texture)
    prep = r.prepare(s.prims)
    path = sequence_files(seq_dir, s.trial, cam.name)["video"]
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = (r.render(s.prims, prep, n, float(led[n])) for n in
              tqdm(range(s.clocks.n_video), desc=f"render {cam.name}", disable=not progress,
                   leave=False, position=i))
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    n = encode_video(tmp, frames, cam.size)
    tmp.replace(path)
    return {"frames": n, "led_px": r.led_px, "distortion_map_residual_px": r.map_residual}


def _render(seq_dir: Path, s: Session, rng, progress: bool, workers: int | None = None) -> dict:
    """Render every camera, in ``workers`` spawned processes (1: in this process)."""
    import multiprocessing as mp

    from .render import floor_texture

    args = (seq_dir, s, floor_texture(rng), progress)
    n_cams = len(s.cams)
    if workers is None:
        workers = 1
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: a forked child can inherit a lock held by a BLAS/OpenCV thread
        with ProcessPoolExecutor(min(workers, n_cams), mp_context=mp.get_context("spawn"),
                                 initializer=_init_job, initargs=(args,)) as ex:
            infos = list(ex.map(_render_camera, range(n_cams)))
    else:
        _init_job(args)
        try:
            infos = [_render_camera(i) for i in range(n_cams)]
        finally:
            _JOB.clear()
    return {cam.name: info for cam, info in zip(s.cams, infos)}


def write(root: Path, s: Session, rngs, video: bool, progress: bool, params: dict,
          workers: int | None = None) -> Path:
    """Write the session under the dataset root ``root``; returns the sequence folder."""
    tick = time.perf_counter()
    sp = s.species
    seq_dir = write_published(root, s.trial, sp, s.birds, s.cams, s.published, s.clocks, s.metadata)
    write_side_files(seq_dir, sp, s.templates, s.mocap.data)
    write_predictions(seq_dir, s.trial, s.cams, sp, s.birds, s.detections)
    s.timings["write_s"] = time.perf_counter() - tick
    render_info = {}
    if video:
        tick = time.perf_counter()
        render_info = _render(seq_dir, s, rngs["render"], progress, workers)
        s.timings["render_s"] = time.perf_counter() - tick
    params = dict(params, **_truth_params(s, render_info))
    write_ground_truth(seq_dir, s.trial, sp, s.birds, s.cams, s.truth, s.poses_video, s.poses_mocap,
                       s.clocks, s.templates, s.visible, s.detections, s.mocap.faults, s.ref_frames,
                       params)
    return seq_dir


def _truth_params(s: Session, render_info: dict) -> dict:
    f = s.mocap.faults
    d3 = np.linalg.norm(s.published.points3d - s.truth.points3d, axis=-1)
    with np.errstate(invalid="ignore"):
        err = {"median_mm": float(np.nanmedian(d3)), "p95_mm": float(np.nanpercentile(d3, 95))}
    return {
        "trial": s.trial, "date": s.date, "species": s.species.name,
        "birds_ids": s.birds, "n_video_frames": s.clocks.n_video, "n_mocap_frames": s.clocks.n_mocap,
        "clocks": s.clocks.to_dict(),
        "sync_arrays": [a.tolist() for a in s.clocks.sync_arrays()],
        "time_base": "seconds on the mo-cap clock, 0 at the first mo-cap row",
        "jitter_mm_per_axis": list(s.mocap.jitter_mm),
        "fault_model": {
            "corrupted_pose_share_of_video_frames": float(len(f[f.kind == "corrupted_pose"])
                                                          / max(s.clocks.n_video, 1)),
            "displaced_marker_mm": [5.0, 30.0], "wrong_correspondence_share": 0.3,
            "label_swap_per_bird_per_20s": 1.0, "label_swap_frames": [3, 30],
            "dropout_start_rate_per_marker_frame": 0.0015, "dropout_frames": [1, 12],
            "counts_mocap_rows": {k: int(v) for k, v in f.kind.value_counts().items()},
        },
        "detector": {"sigma_px_at_ref_length": "sigma_px_4k", "ref_length_px": REF_LENGTH_PX,
                     "occluded_sigma_factor": 3.0, "gross_rate": 0.03},
        "visibility": {"marker_radius_mm": MARKER_RADIUS, "tolerance_mm": VIS_TOL_MM},
        "published_vs_truth_3d": err,
        "sync_box": {"center_mm": list(s.box.center), "size_mm": list(s.box.size),
                     "led_mm": s.box.led.tolist(), "markers": s.box.markers()[0]},
        "arena": {"x_range": list(ARENA.x_range), "y_range": list(ARENA.y_range)},
        "cameras": [{"name": c.name, "K": c.K, "dist": c.dist, "rvec": c.rvec, "tvec": c.tvec,
                     "size": list(c.size), **render_info.get(c.name, {})} for c in s.cams],
        "video": {"codec": "libx264", "fps": "30000/1001", "pix_fmt": "yuv420p", "crf": 20,
                  "bframes": 2} if render_info else None,
        "timings_s": dict(s.timings),
    }
