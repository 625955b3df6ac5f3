"""Raw materials of a synthetic recording (``pop3d synth OUT --raw``).

What a biologist has before anything is assembled: the four videos, the mo-cap
export as a Vicon Nexus Trajectories CSV (with the LED sync object), ChArUco
board views per camera rendered with that camera's true lens, and clicks on
mo-cap markers in the videos. Everything is derived from a written synthetic
sequence and its ``GroundTruth/`` (which stays in the sequence only)::

    OUT/raw/<trial>/videos/<trial>-CamN.mp4      copies of the sequence's videos
    OUT/raw/<trial>/mocap/<trial>.csv            Nexus CSV: Subject:Marker, the noisy, faulty mo-cap
    OUT/raw/<trial>/board/CamN/viewNN.png        ChArUco views (8x11, 24 mm, DICT_4X4_1000 by default)
    OUT/raw/<trial>/marker_clicks.csv            camera,frame,subject,marker,x,y (1 px noise)

Board views are rendered by ray casting through the inverse distortion
(``cv2.undistortPoints`` per pixel, then the board plane), never by the
projection the calibration fits.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np

from ..atomic import atomic_write
from ..camera import Camera
from ..calib.charuco import BoardSpec
from ..io.pipeline_files import raw_tracking_path, read_raw_tracking
from ..mocap import MocapData

__all__ = ["write_raw", "render_board_view", "board_poses", "clicks_from_truth", "nexus_labels",
           "CLICK_COLUMNS"]

CLICK_COLUMNS = ["camera", "frame", "subject", "marker", "x", "y"]


def _cameras(truth: dict) -> list[Camera]:
    return [Camera(np.array(c["K"], float), np.array(c["dist"], float).ravel(), np.array(c["rvec"], float).ravel(),
                   np.array(c["tvec"], float).ravel(), tuple(c["size"]), c["name"]) for c in truth["cameras"]]


def nexus_labels(labels, birds) -> list[str]:
    """``<bird>_<marker>`` / ``SyncBox_led1`` -> Nexus ``Subject:Marker`` (bird IDs may hold ``_``)."""
    out = []
    for lab in labels:
        bird = next((b for b in birds if lab.startswith(b + "_")), None)
        subject, marker = (bird, lab[len(bird) + 1:]) if bird else lab.rsplit("_", 1)
        out.append(f"{subject}:{marker}")
    return out


# ----------------------------------------------------------------------------- board views
def _rays(cam: Camera) -> np.ndarray:
    """(H*W, 3) undistorted viewing rays (z = 1) of every pixel centre of ``cam``."""
    w, h = cam.size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    px = np.stack([u, v], -1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    xy = cv2.undistortPoints(px, cam.K, cam.dist.reshape(1, -1), criteria=crit).reshape(-1, 2)
    return np.concatenate([xy, np.ones((len(xy), 1))], 1)


def render_board_view(flat, px_per_mm: float, rays, size, rvec, tvec, rng=None) -> np.ndarray:
    """The flat board image seen from pose (rvec, tvec) (board mm -> camera), grey uint8 (H, W).

    Parameters
    ----------
    flat : (h, w) uint8 board image at ``px_per_mm``.
    rays : (H*W, 3) from the camera's inverse distortion (see ``_rays``).
    rng : numpy Generator, optional (2 grey levels of noise).
    """
    w, h = size
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    n = R[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (n @ t) / (rays @ n)
    pb = (lam[:, None] * rays - t) @ R  # R^T (X - t): board coordinates, mm
    mx = (pb[:, 0] * px_per_mm - 0.5).reshape(h, w).astype(np.float32)
    my = (pb[:, 1] * px_per_mm - 0.5).reshape(h, w).astype(np.float32)
    bad = ~(lam > 0).reshape(h, w)
    mx[bad] = -1e6
    img = cv2.remap(flat, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=235)
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    if rng is not None:
        img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
    return img


def board_poses(n: int, spec: BoardSpec, cam: Camera, rng) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) rvecs and (n, 3) tvecs (board mm -> camera) spread over the image, tilted up to 35 deg.

    The board fills 55-90 % of the image height, its centre aimed at a point
    drawn over the whole image (corners included).
    """
    w, h = cam.size
    bw, bh = spec.squares_x * spec.square_mm, spec.squares_y * spec.square_mm
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    rvecs, tvecs = [], []
    for _ in range(n):
        R, _ = cv2.Rodrigues(np.deg2rad(rng.uniform(-35, 35, 3) * np.array([1, 1, 0.5])))
        z = fy * bh / (rng.uniform(0.55, 0.9) * h)
        u, v = rng.uniform(0.05, 0.95) * w, rng.uniform(0.08, 0.92) * h
        centre = np.array([(u - cx) * z / fx, (v - cy) * z / fy, z])
        rvecs.append(cv2.Rodrigues(R)[0].ravel())
        tvecs.append(centre - R @ np.array([bw / 2, bh / 2, 0.0]))
    return np.array(rvecs), np.array(tvecs)


def flat_board(spec: BoardSpec, min_px_per_mm: float) -> tuple[np.ndarray, float]:
    """The board drawn flat, (h, w) uint8, at a whole number of pixels per square, and its px per mm.

    OpenCV draws each square from ``int(i * side)`` to ``int((i + 1) * side)``; at
    a fractional side (3840x2160: 530.125 px) the squares' edges then sit up to
    one pixel from ``i * side`` in a fixed pattern and x and y differ in scale
    (1.3e-4), so the drawn board was not the board of the calibration (a 4K
    view's corners 0.17 px rms from their true projections, the principal
    point up to 1.2 px off). A whole side draws them exactly.
    """
    side = int(np.ceil(min_px_per_mm * spec.square_mm))
    flat = spec.board().generateImage((spec.squares_x * side, spec.squares_y * side), marginSize=0, borderBits=1)
    return flat, side / spec.square_mm


def write_board_views(folder: Path, cam: Camera, spec: BoardSpec, n_views: int, rng) -> list[Path]:
    """Render ``n_views`` PNGs of the board with ``cam``'s true lens into ``folder``."""
    rays = _rays(cam)
    image_px_per_mm = cam.size[1] * 0.9 / (spec.squares_y * spec.square_mm)  # largest board in the image
    # >= 3 board pixels per image pixel (coarser biases fx)
    flat, px_per_mm = flat_board(spec, max(8.0, 3.0 * image_px_per_mm))
    flat = cv2.GaussianBlur(flat, (0, 0), 0.5 * px_per_mm / image_px_per_mm)  # anti-alias
    rvecs, tvecs = board_poses(n_views, spec, cam, rng)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, (r, t) in enumerate(zip(rvecs, tvecs)):
        ok, buf = cv2.imencode(".png", render_board_view(flat, px_per_mm, rays, cam.size, r, t, rng))
        path = folder / f"view{i:02d}.png"
        with atomic_write(path, "wb") as fh:
            fh.write(buf.tobytes())
        out.append(path)
    return out


# ----------------------------------------------------------------------------- clicks
def _true_markers(seq_dir: Path, species, birds) -> tuple[np.ndarray, list[str]]:
    """(F, B, M, 3) true marker positions at the video exposures, world mm; marker names (M,)."""
    gt = seq_dir / "GroundTruth"
    poses = np.load(gt / "poses.npz")
    R, t = poses["R_video"], poses["t_video"]  # (F, B, NB, 3, 3), (F, B, NB, 3)
    tmpl = json.loads((gt / "templates.json").read_text())
    names = [m for body in species.bodies for m in body.markers]
    out = np.full(R.shape[:2] + (len(names), 3), np.nan)
    j = 0
    for k, body in enumerate(species.bodies):
        for m in body.markers:
            p = np.array([tmpl[b]["bodies"][body.prefix][m] for b in birds])  # (B, 3)
            out[:, :, j] = np.einsum("fbij,bj->fbi", R[:, :, k], p) + t[:, :, k]
            j += 1
    return out, names


def clicks_from_truth(cam: Camera, markers, visible, n: int, rng, noise_px: float = 1.0,
                      margin_px: float = 4.0) -> np.ndarray:
    """Clicks spread over the image and the recording: (n, 5) rows frame, bird, marker, x, y.

    Parameters
    ----------
    markers : (F, B, M, 3) true marker positions, world mm.
    visible : (F, B, M) bool, marker seen by this camera.
    n : int, clicks wanted (fewer if fewer markers are seen).

    Candidates are every visible (frame, bird, marker); the clicks are chosen by
    farthest-point sampling in (x / W, y / H, frame / F), then get Gaussian noise
    of ``noise_px`` per axis.
    """
    F, B, M, _ = markers.shape
    uv = cam.project(markers.reshape(-1, 3)).reshape(F, B, M, 2)
    w, h = cam.size
    ok = visible & np.all(np.isfinite(uv), -1)
    ok &= (uv[..., 0] >= margin_px) & (uv[..., 0] <= w - 1 - margin_px)
    ok &= (uv[..., 1] >= margin_px) & (uv[..., 1] <= h - 1 - margin_px)
    f, b, m = np.nonzero(ok)
    if f.size == 0:
        return np.empty((0, 5))
    feat = np.stack([uv[f, b, m, 0] / w, uv[f, b, m, 1] / h, f / max(F - 1, 1)], 1)
    chosen = [int(rng.integers(f.size))]
    d = np.linalg.norm(feat - feat[chosen[0]], axis=1)
    for _ in range(min(n, f.size) - 1):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(feat - feat[chosen[-1]], axis=1))
    c = np.array(chosen)
    xy = uv[f[c], b[c], m[c]] + rng.normal(0, noise_px, (c.size, 2))
    rows = np.column_stack([f[c], b[c], m[c], xy])
    return rows[np.lexsort((rows[:, 1], rows[:, 0]))]


def _write_clicks(path: Path, cams, per_cam, birds, names) -> None:
    with atomic_write(path, "w") as fh:
        fh.write(",".join(CLICK_COLUMNS) + "\n")
        for cam, rows in zip(cams, per_cam):
            for fr, b, m, x, y in rows:
                fh.write(f"{cam.name},{int(fr)},{birds[int(b)]},{names[int(m)]},{x:.3f},{y:.3f}\n")


# ----------------------------------------------------------------------------- all of it
def write_raw(seq_dir, out_root, seed: int = 0, n_views: int = 30, n_clicks: int = 30,
              spec: BoardSpec | None = None) -> Path:
    """Write the raw materials of the synthetic sequence ``seq_dir`` to ``out_root/raw/<trial>/``.

    Returns the raw trial folder. Deterministic for ``seed``.
    """
    from ..io.dataset import read_sequence

    seq_dir = Path(seq_dir)
    spec = spec or BoardSpec()
    seq = read_sequence(seq_dir)
    truth = json.loads((seq_dir / "GroundTruth" / "truth.json").read_text())
    cams = _cameras(truth)
    trial = seq_dir.name
    raw = Path(out_root) / "raw" / trial
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 21]))
    for cam, video in zip(cams, seq.video_paths):
        if video is not None and Path(video).exists():
            dst = raw / "videos" / f"{trial}-{cam.name}.mp4"
            dst.parent.mkdir(parents=True, exist_ok=True)
            with atomic_write(dst, "wb") as fh, open(video, "rb") as src:
                shutil.copyfileobj(src, fh, 1 << 20)
    mocap = read_raw_tracking(raw_tracking_path(seq_dir), float(truth["clocks"].get("mocap_rate", 100.0)))
    from ..mocap.vicon import write_vicon_csv

    (raw / "mocap").mkdir(parents=True, exist_ok=True)
    write_vicon_csv(raw / "mocap" / f"{trial}.csv",
                    MocapData(nexus_labels(mocap.labels, seq.birds), mocap.points, mocap.frames, mocap.rate))
    for cam in cams:
        write_board_views(raw / "board" / cam.name, cam, spec, n_views, rng)
    markers, names = _true_markers(seq_dir, seq.species, seq.birds)
    vis = np.load(seq_dir / "GroundTruth" / "visibility.npz")["visibility_points"]  # (C, F, B, P)
    idx = [seq.species.point_index(m) for m in names]
    per_cam = [clicks_from_truth(cam, markers, vis[c][:, :, idx], n_clicks, rng) for c, cam in enumerate(cams)]
    _write_clicks(raw / "marker_clicks.csv", cams, per_cam, seq.birds, names)
    return raw
