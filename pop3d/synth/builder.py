"""Small in-memory rigs and sequences (real :class:`~pop3d.camera.Camera` and
:class:`~pop3d.sequence.Sequence` objects, no files, no video) for tests, benchmarks and demos.

``pop3d synth`` writes a whole synthetic session to disk; this module builds the few-frame
objects that a reader/writer round trip, a Session or a window needs, in milliseconds:

* :func:`ring_cameras`: C cameras on a ring around the arena centre (3D-POP-like 4K lenses).
* :func:`corner_cameras`: 4 distortion-free cameras on the arena corners (small images).
* :func:`sequence_from_points`: a Sequence from (F, B, P, 3) world points and cameras:
  2D by ``Camera.project``, boxes by the published rule (:func:`pop3d.bbox.published_bbox`)
  or padded point bounds, points outside the image set to NaN.
* :func:`small_sequence`: random points near the centre, seen by :func:`ring_cameras`.
* :func:`walking_sequence`: birds walking in circles, seen by :func:`corner_cameras`.

Camera poses come from :func:`pop3d.synth.rig.look_at` (the one look-at builder).
"""

from __future__ import annotations

from collections.abc import Sequence as Seq
from pathlib import Path

import numpy as np

from ..bbox import published_bbox
from ..camera import Camera
from ..sequence import Sequence
from ..species import Species, default_species
from ..sync import SyncMap
from .rig import look_at

__all__ = ["ring_cameras", "corner_cameras", "sequence_from_points", "small_sequence", "walking_sequence"]

RING_DISTORTION = (0.03, -0.06, -0.002, -0.002, 0.05)
"""k1, k2, p1, p2, k3 of :func:`ring_cameras` (about the published 3D-POP lenses)."""


def ring_cameras(n: int = 4, size: tuple[int, int] = (3840, 2160), radius_mm: float = 3000.0,
                 height_mm: float = 1600.0, focal_4k_px: float = 2600.0) -> list[Camera]:
    """``n`` cameras on a ring ``radius_mm`` out and ``height_mm`` up, looking at the arena centre.

    Parameters
    ----------
    n : int, cameras (named Cam1..CamN), the first at 180/n degrees.
    size : (W, H) px; the focal length scales with W (``focal_4k_px`` at 3840 px).

    Returns
    -------
    list of Camera, (C,), with :data:`RING_DISTORTION` and the principal point at the image centre.
    """
    f = focal_4k_px * size[0] / 3840
    K = np.array([[f, 0, size[0] / 2 - 0.5], [0, f, size[1] / 2 - 0.5], [0, 0, 1.0]])
    cams = []
    for i in range(n):
        a = 2 * np.pi * (i + 0.5) / n
        centre = np.array([radius_mm * np.cos(a), radius_mm * np.sin(a), height_mm])
        rvec, tvec = look_at(centre, np.zeros(3))
        cams.append(Camera(K, np.array(RING_DISTORTION), rvec, tvec, size, f"Cam{i + 1}"))
    return cams


CORNERS_MM = ((-1800, -2100, 1600), (1800, -2100, 1600), (1800, 2100, 1600), (-1800, 2100, 1600))
"""(4, 3) world mm, the centres of :func:`corner_cameras`."""


def corner_cameras(size: tuple[int, int] = (320, 180), focal_px: float = 260.0,
                   target_mm: Seq[float] = (0.0, 0.0, 150.0)) -> list[Camera]:
    """4 distortion-free cameras at :data:`CORNERS_MM` looking at ``target_mm`` (Cam1..Cam4).

    The principal point is the image centre ((W - 1) / 2, (H - 1) / 2) px.
    """
    K = np.array([[focal_px, 0, (size[0] - 1) / 2], [0, focal_px, (size[1] - 1) / 2], [0, 0, 1.0]])
    cams = []
    for i, centre in enumerate(CORNERS_MM):
        rvec, tvec = look_at(centre, target_mm)
        cams.append(Camera(K, np.zeros(5), rvec, tvec, size, f"Cam{i + 1}"))
    return cams


def _padded_boxes(points2d: np.ndarray, pad_px: float) -> np.ndarray:
    """(C, F, B, 4) x, y, w, h px: the bounds of all of a bird's points, ``pad_px`` wider each side."""
    lo, hi = np.nanmin(points2d, axis=3), np.nanmax(points2d, axis=3)
    return np.concatenate([lo - pad_px, hi - lo + 2 * pad_px], axis=-1)


def sequence_from_points(points3d: np.ndarray, cameras: list[Camera], birds: Seq[str], name: str = "SynthSeq",
                         species: Species | None = None, sync: Seq[SyncMap | None] | None = None,
                         box_pad_px: float | None = None, hide_outside: bool = True,
                         path: Path | None = None) -> Sequence:
    """A Sequence seeing ``points3d`` with ``cameras`` (no files, no video).

    Parameters
    ----------
    points3d : (F, B, P, 3) float64, world mm, NaN = missing (P: the species' published points).
    cameras : (C,) Camera.
    birds : (B,) identities.
    box_pad_px : float, optional
        None: boxes by the published rule (markers excluded, from the points in the image);
        a number: the bounds of all of a bird's projected points, that much wider each side.
    hide_outside : bool
        Set 2D points outside their image to NaN (as the published 2D files are), after the boxes.
    sync : (C,) SyncMap, optional (default: none).

    Returns
    -------
    Sequence with ``points2d`` (C, F, B, P, 2) px, ``bbox`` (C, F, B, 4) px, ``frame_counts`` F per
    camera, no ``video_paths``, ``path`` as given (None: not on disk).
    """
    sp = species or default_species()
    p3 = np.asarray(points3d, dtype=np.float64)
    p2 = np.stack([c.project(p3) for c in cameras])
    if box_pad_px is None:
        box = np.stack([published_bbox(p2[i], sp.point_is_marker) for i in range(len(cameras))])
    else:
        box = _padded_boxes(p2, box_pad_px)
    if hide_outside:
        inside = np.stack([c.in_image(p2[i]) for i, c in enumerate(cameras)])
        p2 = np.where(inside[..., None], p2, np.nan)
    n = int(p3.shape[0])
    return Sequence(name, path, sp, list(birds), list(cameras), p3, p2, box, None,
                    list(sync) if sync is not None else [None] * len(cameras), [n] * len(cameras),
                    [None] * len(cameras), {}, [])


def small_sequence(n_frames: int = 12, birds: Seq[str] = ("452_0107", "54_0107"), seed: int = 0) -> Sequence:
    """Random points 60 mm around (0, 0, 180) mm seen by 4 :func:`ring_cameras` (4K), for readers/writers.

    Bird 0's head is missing in frame 3 (an untracked rigid body); each camera has the
    same 3-flash SyncMap (video 0, 150, 300 -> mo-cap 101, 601, 1101); the trial is
    ``Sequence7_n02_01072022``.
    """
    rng = np.random.default_rng(seed)
    sp = default_species()
    p3 = rng.normal(0, 60, size=(n_frames, len(birds), sp.n_points, 3)) + np.array([0, 0, 180.0])
    p3[min(3, n_frames - 1), 0, sp.body_point_index("hd")] = np.nan
    cams = ring_cameras()
    sync = [SyncMap(np.array([0, 150, 300]), np.array([101, 601, 1101])) for _ in cams]
    return sequence_from_points(p3, cams, birds, "Sequence7_n02_01072022", sp, sync=sync)


def walking_points(n_frames: int, n_birds: int, species: Species, seed: int = 0) -> np.ndarray:
    """(F, B, P, 3) world mm: bird b walks a circle of radius 600 + 300 b mm at 0.8 rad/s (30 fps),
    its body a fixed random layout (head 60 mm ahead, 80 mm above), 150 mm above the floor."""
    rng = np.random.default_rng(seed)
    layout = rng.normal(0, 25, (species.n_points, 3))
    layout[species.point_body == 1] += [60, 0, 80]
    layout[:, 2] += 150
    t = np.arange(n_frames) / 30.0
    pts = np.empty((n_frames, n_birds, species.n_points, 3))
    for b in range(n_birds):
        ang = t * 0.8 + b * np.pi / max(n_birds, 1)
        r = 600 + 300 * b
        centre = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(ang)], -1)
        c, s = np.cos(ang + np.pi / 2), np.sin(ang + np.pi / 2)
        rot = np.zeros((n_frames, 3, 3))
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1
        pts[:, b] = np.einsum("fij,pj->fpi", rot, layout) + centre[:, None]
    return pts


def walking_sequence(n_frames: int = 60, n_birds: int = 2, size: tuple[int, int] = (320, 180),
                     seed: int = 0) -> Sequence:
    """Birds walking in circles (:func:`walking_points`) seen by 4 :func:`corner_cameras`, for the app.

    Bird 1's head is missing on frames 10-14 (a mo-cap gap) when there are two birds or more;
    boxes are the points' bounds 20 px wider each side; 2D points are kept outside the image
    (a bird walking out of view is drawn at the edge); birds are ``100_0107``, ``101_0107``, ...;
    the sequence is named ``FakeSeq`` at ``/nonexistent/FakeSeq`` (nothing is on disk).
    """
    sp = default_species()
    pts = walking_points(n_frames, n_birds, sp, seed)
    if n_birds > 1:
        pts[10:15, 1][:, sp.point_body == 1] = np.nan
    return sequence_from_points(pts, corner_cameras(size), [f"{100 + b}_0107" for b in range(n_birds)],
                                "FakeSeq", sp, box_pad_px=20.0, hide_outside=False,
                                path=Path("/nonexistent/FakeSeq"))
