"""A tiny synthetic sequence for tests, benchmarks and docs (no video).

Birds walk on circles in a 4-camera rig; each bird's points are a fixed
template moved rigidly (yaw only) and projected with :meth:`Camera.project`.
Real synthetic sessions come from ``pop3d synth``; this exists so the export
code can be tested on arrays alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..camera import Camera
from ..species import default_species
from .source import ExportSource, build_source

__all__ = ["demo_rig", "demo_points3d", "demo_source", "write_demo_sequence"]


def demo_rig(size=(480, 270), n_cameras: int = 4, radius: float = 3000.0) -> list[Camera]:
    """Cameras on a ring looking at the arena centre, (C,) Camera."""
    w, h = size
    f = 0.7 * w
    cams = []
    for c in range(n_cameras):
        a = 2 * np.pi * c / n_cameras + 0.3
        centre = np.array([radius * np.cos(a), radius * np.sin(a), 1500.0])
        z = -centre / np.linalg.norm(centre)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        rvec = _rvec(R)
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
        dist = np.array([0.02, -0.01, 0, 0, 0])
        cams.append(Camera(K, dist, rvec, -R @ centre, size, f"Cam{c + 1}"))
    return cams


def _rvec(R) -> np.ndarray:
    import cv2
    return cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].ravel()


def _template(species) -> np.ndarray:
    """(P, 3) mm: a pigeon-sized point template, x forward, z up."""
    rng = np.random.default_rng(7)
    pts = []
    for name, body in zip(species.point_names, species.point_body):
        if body == 0:       # backpack: 250 x 100 x 100 mm around the origin
            p = rng.uniform([-120, -50, -40], [100, 50, 50])
        else:               # head: 60 mm sphere ahead and above
            p = np.array([150.0, 0, 90]) + rng.uniform(-30, 30, 3)
        if name.endswith("beak"):
            p = np.array([200.0, 0.0, 80.0])
        pts.append(p)
    return np.asarray(pts)


def demo_points3d(n_frames: int = 30, n_birds: int = 2, species=None, seed: int = 0) -> np.ndarray:
    """(F, B, P, 3) float64 world mm: birds walking on circles (radius 400-1200 mm)."""
    species = species or default_species()
    tpl = _template(species)
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / 30.0
    out = np.empty((n_frames, n_birds, len(tpl), 3))
    for b in range(n_birds):
        r = 400.0 + 800.0 * b / max(n_birds - 1, 1)
        w = rng.uniform(0.3, 0.8) * (1 if b % 2 else -1)
        ph = rng.uniform(0, 2 * np.pi)
        ang = ph + w * t
        pos = np.stack([r * np.cos(ang), r * np.sin(ang), np.full_like(ang, 150.0)], axis=-1)
        yaw = ang + np.sign(w) * np.pi / 2
        c, s = np.cos(yaw), np.sin(yaw)
        x = tpl[None, :, 0] * c[:, None] - tpl[None, :, 1] * s[:, None]
        y = tpl[None, :, 0] * s[:, None] + tpl[None, :, 1] * c[:, None]
        out[:, b] = np.stack([x, y, np.broadcast_to(tpl[:, 2], x.shape)], axis=-1) + pos[:, None]
    return out


def demo_source(n_frames: int = 30, n_birds: int = 2, size=(480, 270),
                name: str = "Sequence1_n02_01072022", birds=None, **extra) -> ExportSource:
    """An :class:`ExportSource` of :func:`demo_points3d` seen by :func:`demo_rig`."""
    species = default_species()
    cams = demo_rig(size)
    p3 = demo_points3d(n_frames, n_birds, species)
    p2 = np.stack([cam.project(p3) for cam in cams])
    birds = birds or tuple(f"{450 + b}_0107" for b in range(n_birds))
    return build_source(name, species, birds, [c.name for c in cams], [c.size for c in cams], p2,
                        points3d=p3, cameras=cams, **extra)


def write_demo_sequence(root, n_frames: int = 20, n_birds: int = 2, size=(480, 270),
                        videos: bool = True, sequence: int = 1, date: str = "01072022",
                        seed: int = 0, radius: float = 2.0):
    """Write a demo sequence in the published layout (and painted videos).

    Every keypoint is painted in every frame as a filled disc of its species
    colour (projected with ``cv2.projectPoints``, independently of
    :meth:`Camera.project`), over the numbered test-video background of
    :mod:`pop3d.video.testvideo`, so exported images can be checked both for
    frame exactness (barcode) and for keypoint placement (colour under a keypoint).

    Parameters
    ----------
    root : Path, dataset root (``Pop3DMetadata.csv`` and ``PigeonNN/<trial>/`` are written).
    n_frames, n_birds : int
    size : (W, H) px, even.
    videos : bool, write ``Videos/<trial>-CamN.mp4``.

    Returns
    -------
    Path of the sequence folder.
    """
    from ..bbox import published_bbox
    from ..io.dataset import write_sequence
    from ..sequence import Sequence

    species = default_species()
    cams = demo_rig(size)
    p3 = demo_points3d(n_frames, n_birds, species, seed)
    raw = np.stack([cam.project(p3) for cam in cams])                  # (C, F, B, P, 2)
    inside = np.stack([cam.in_image(raw[c]) & cam.in_front(p3) for c, cam in enumerate(cams)])
    p2 = np.where(inside[..., None], raw, np.nan)
    box = np.stack([published_bbox(raw[c], species.point_is_marker) for c in range(len(cams))])
    birds = [f"{450 + b}_{date[:4]}" for b in range(n_birds)]
    name = f"Sequence{sequence}_n{n_birds:02d}_{date}"
    seq = Sequence(name, Path(root) / name, species, birds, cams, p3, p2, box,
                   metadata={"ViconTrial": f"training_{date}_{sequence:02d}"})
    seq_dir = write_sequence(seq, root)
    if videos:
        for cam in cams:
            _paint_video(seq_dir / "Videos" / f"{name}-{cam.name}.mp4", cam, p3, species, radius)
    return seq_dir


def _paint_video(path, cam, p3, species, radius) -> None:
    """H.264 video (B-frames) of numbered frames with painted keypoints."""
    from fractions import Fraction

    import av
    import cv2

    from ..video.testvideo import render_test_frame

    path.parent.mkdir(parents=True, exist_ok=True)
    kp = p3[:, :, species.keypoint_point_index]                       # (F, B, K, 3)
    F, B, K = kp.shape[:3]
    flat = kp.reshape(-1, 3)
    ok = ~np.isnan(flat).any(axis=1)
    px = np.full((flat.shape[0], 2), np.nan)
    if ok.any():
        px[ok] = cv2.projectPoints(flat[ok], cam.rvec, cam.tvec, cam.K, cam.dist)[0].reshape(-1, 2)
    px = px.reshape(F, B, K, 2)
    depth = cam.to_camera(kp)[..., 2]
    colors = [k.rgb for k in species.keypoints]
    with av.open(str(path), "w", format="mp4") as out:
        stream = out.add_stream("libx264", rate=Fraction(30000, 1001))
        stream.width, stream.height, stream.pix_fmt = cam.size[0], cam.size[1], "yuv420p"
        tb = Fraction(1, 30000)
        stream.time_base = stream.codec_context.time_base = tb
        stream.options = {"crf": "12", "preset": "veryfast",
                          "x264-params": "keyint=12:min-keyint=12:scenecut=0:bframes=2"}
        for f in range(F):
            img = render_test_frame(f, cam.size)
            img[int(0.12 * cam.size[1]) + 1:] //= 3                   # darker below the barcode
            order = np.argsort(-np.nan_to_num(depth[f], nan=-1).ravel())   # far first
            for j in order:
                b, k = divmod(int(j), K)
                if np.isfinite(px[f, b, k]).all():
                    c = (int(round(px[f, b, k, 0] * 16)), int(round(px[f, b, k, 1] * 16)))
                    cv2.circle(img, c, int(round(radius * 16)), colors[k], -1, cv2.LINE_AA, shift=4)
            frame = av.VideoFrame.from_ndarray(img, format="rgb24").reformat(format="yuv420p")
            frame.pts, frame.time_base = f * 1001, tb
            out.mux(stream.encode(frame))
        out.mux(stream.encode(None))
