"""Camera intrinsics from a ChArUco board seen in a video or an image folder.

The board is described by :class:`BoardSpec` (squares across x rows, square and
marker side in mm, ArUco dictionary, legacy pattern for boards printed with
OpenCV < 4.6).  :func:`detect_source` finds the board in every image (or every
n-th video frame), :func:`select_views` keeps a well-spread subset, and
:func:`calibrate_intrinsics` runs ``cv2.calibrateCamera`` with iterative
rejection of views whose own reprojection error is far above the rest.

Pixels follow the OpenCV convention (pixel centres at integer coordinates),
board coordinates are mm in the board plane (z = 0).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pop3d.errors import Pop3dError
from pop3d.video.probe import iter_frames

__all__ = [
    "BoardSpec", "Detection", "IntrinsicsResult", "parse_squares", "iter_images",
    "detect_board", "detect_source", "select_views", "calibrate_intrinsics",
    "coverage_grid",
]

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"}
VIDEO_SUFFIXES = {".mp4", ".mov", ".avi", ".mkv", ".mts", ".m4v"}
MIN_CORNERS = 6


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board.

    Parameters
    ----------
    squares_x, squares_y : int
        Number of chessboard squares across and down (``--squares 8x11``).
    square_mm, marker_mm : float
        Side of a chessboard square and of an ArUco marker, mm.
    dictionary : str
        Name of an OpenCV predefined dictionary, e.g. ``"DICT_4X4_1000"``.
    legacy : bool
        Use the corner pattern of boards generated with OpenCV older than 4.6.
    """

    squares_x: int = 8
    squares_y: int = 11
    square_mm: float = 24.0
    marker_mm: float = 18.75
    dictionary: str = "DICT_4X4_1000"
    legacy: bool = False

    def __post_init__(self):
        if self.squares_x < 2 or self.squares_y < 2:
            raise Pop3dError(f"board needs at least 2x2 squares, got {self.squares_x}x{self.squares_y}")
        if not 0 < self.marker_mm < self.square_mm:
            raise Pop3dError(f"marker side ({self.marker_mm} mm) must be positive and smaller "
                             f"than the square side ({self.square_mm} mm)")
        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            raise Pop3dError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_1000)")

    def board(self) -> cv2.aruco.CharucoBoard:
        """Build the OpenCV board object."""
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        n_markers = (self.squares_x * self.squares_y) // 2
        if n_markers > dictionary.bytesList.shape[0]:
            raise Pop3dError(f"{self.dictionary} has {dictionary.bytesList.shape[0]} markers, "
                             f"the board needs {n_markers}")
        board = cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_mm,
                                       self.marker_mm, dictionary)
        board.setLegacyPattern(self.legacy)
        return board

    @property
    def corners_mm(self) -> np.ndarray:
        """(N, 3) float64 board-plane positions of the inner chessboard corners, mm."""
        return np.asarray(self.board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)


def parse_squares(text: str) -> tuple[int, int]:
    """Parse ``"8x11"`` into ``(8, 11)``; raise :class:`Pop3dError` otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", text)
    if not m:
        raise Pop3dError(f"--squares must look like 8x11, got {text!r}")
    return int(m.group(1)), int(m.group(2))


@dataclass
class Detection:
    """The board found in one image.

    Attributes
    ----------
    name : str
        Image file name or ``"frame <n>"`` (0-based frame index of the video).
    corners_px : (N, 2) float64
        Detected ChArUco corners, px.
    ids : (N,) int64
        Corner ids, index into :attr:`BoardSpec.corners_mm`.
    """

    name: str
    corners_px: np.ndarray
    ids: np.ndarray


@dataclass
class IntrinsicsResult:
    """Outcome of :func:`calibrate_intrinsics`.

    Attributes
    ----------
    K : (3, 3) float64 camera matrix, px.
    dist : (5,) float64 k1, k2, p1, p2, k3.
    size : (W, H) image size, px.
    rms : float, overall reprojection RMS of the used views, px.
    used : list of str, names of the views used in the final fit.
    per_image_rms : (U,) float64 per used view, px.
    rejected : dict name -> reason for views dropped for their error.
    skipped : list of str, views not chosen because others cover the same place and pose.
    coverage : float, fraction of a 10x10 image grid holding at least one used corner.
    rvecs, tvecs : (U, 3) float64 board poses (board -> camera, mm).
    """

    K: np.ndarray
    dist: np.ndarray
    size: tuple[int, int]
    rms: float
    used: list[str]
    per_image_rms: np.ndarray
    rejected: dict[str, str] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    coverage: float = 0.0
    rvecs: np.ndarray | None = None
    tvecs: np.ndarray | None = None

    def summary(self) -> dict:
        """JSON-ready summary (focal lengths, principal point, rms, counts)."""
        return {
            "rms": float(self.rms), "n_images": len(self.used), "n_rejected": len(self.rejected),
            "n_skipped": len(self.skipped),
            "fx": float(self.K[0, 0]), "fy": float(self.K[1, 1]),
            "cx": float(self.K[0, 2]), "cy": float(self.K[1, 2]),
            "distortions": [float(v) for v in self.dist], "size": list(self.size),
            "coverage": float(self.coverage),
            "per_image_rms": {n: float(e) for n, e in zip(self.used, self.per_image_rms)},
            "rejected": dict(self.rejected),
        }


def _natural_key(path: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def iter_images(source, step: int = 1):
    """Yield ``(name, gray, size)`` for an image folder or a video.

    Parameters
    ----------
    source : str or Path
        Folder of images (natural sort order) or a video file.
    step : int
        Use every ``step``-th image or frame.

    Yields
    ------
    name : str
    gray : (H, W) uint8
    size : (W, H)
    """
    source = Path(source)
    if source.is_dir():
        files = sorted((p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                       key=_natural_key)
        if not files:
            raise Pop3dError(f"{source}: no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in this folder")
        for path in files[::step]:
            gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if gray is None:
                raise Pop3dError(f"{path}: cannot read this image")
            yield path.name, gray, (gray.shape[1], gray.shape[0])
    elif source.is_file():
        yield from _iter_video(source, step)
    else:
        raise Pop3dError(f"{source}: no such file or folder")


def _iter_video(path: Path, step: int):
    """Every ``step``-th frame of a video as (name, (H, W) uint8 grey, (W, H)); FormatError naming the file."""
    for n, gray in iter_frames(path, "gray", step):
        yield f"frame {n}", gray, (gray.shape[1], gray.shape[0])


def detect_board(gray: np.ndarray, spec: BoardSpec, name: str = "",
                 detector: cv2.aruco.CharucoDetector | None = None) -> Detection | None:
    """Find the ChArUco corners in one grayscale image.

    Parameters
    ----------
    gray : (H, W) uint8
    spec : BoardSpec
    name : str
        Recorded in the detection.
    detector : CharucoDetector, optional
        Reuse one across images.

    Returns
    -------
    Detection or None
        None when fewer than 6 non-collinear corners were found.
    """
    detector = detector or cv2.aruco.CharucoDetector(spec.board())
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < MIN_CORNERS:
        return None
    ids = ids.reshape(-1).astype(np.int64)
    board = detector.getBoard()
    if board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return None
    return Detection(name, corners.reshape(-1, 2).astype(np.float64), ids)


def detect_source(source, spec: BoardSpec, step: int = 1, progress=None):
    """Detect the board in every image of ``source``.

    Returns
    -------
    detections : list of Detection
    size : (W, H) image size, px
    n_images : int, images looked at
    """
    detector = cv2.aruco.CharucoDetector(spec.board())
    detections, size, n_images = [], None, 0
    for name, gray, this_size in iter_images(source, step):
        if size is None:
            size = this_size
        elif this_size != size:
            raise Pop3dError(f"{source}: {name} is {this_size[0]}x{this_size[1]} px, "
                             f"earlier images are {size[0]}x{size[1]}")
        n_images += 1
        det = detect_board(gray, spec, name, detector)
        if det is not None:
            detections.append(det)
        if progress is not None:
            progress.update(1)
    if n_images == 0:
        raise Pop3dError(f"{source}: no images or frames to read")
    return detections, size, n_images


def _view_features(det: Detection, size) -> np.ndarray:
    """(4,) position (x, y), extent and elongation of a detection, image-normalised."""
    pts = det.corners_px / np.asarray(size, dtype=np.float64)
    centre = pts.mean(axis=0)
    cov = np.cov(pts.T) if len(pts) > 2 else np.eye(2) * 1e-6
    evals = np.sqrt(np.clip(np.linalg.eigvalsh(cov), 0, None))
    return np.array([centre[0], centre[1], 2 * evals.sum(), evals[0] / max(evals[1], 1e-9)])


def select_views(detections: list[Detection], size, max_views: int = 40) -> list[Detection]:
    """Choose up to ``max_views`` detections that spread over image and pose.

    Greedy farthest-point sampling on (centre x, centre y, extent, elongation),
    starting from the detection with the most corners.
    """
    if len(detections) <= max_views:
        return list(detections)
    feats = np.array([_view_features(d, size) for d in detections])
    chosen = [int(np.argmax([len(d.ids) for d in detections]))]
    dist = np.linalg.norm(feats - feats[chosen[0]], axis=1)
    while len(chosen) < max_views:
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(feats - feats[nxt], axis=1))
    return [detections[i] for i in sorted(chosen)]


def coverage_grid(points_px: np.ndarray, size, cells: int = 10) -> np.ndarray:
    """Count points per cell of a ``cells x cells`` grid over the image.

    Parameters
    ----------
    points_px : (N, 2) float64, px
    size : (W, H)

    Returns
    -------
    (cells, cells) int64, row = y cell
    """
    w, h = size
    gx = np.clip(((points_px[:, 0] + 0.5) / w * cells).astype(int), 0, cells - 1)
    gy = np.clip(((points_px[:, 1] + 0.5) / h * cells).astype(int), 0, cells - 1)
    grid = np.zeros((cells, cells), dtype=np.int64)
    np.add.at(grid, (gy, gx), 1)
    return grid


def _calibrate_once(dets, obj_all, size, flags):
    obj = [obj_all[d.ids].astype(np.float32) for d in dets]
    img = [d.corners_px.astype(np.float32) for d in dets]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, tuple(size), None, None,
                                                     flags=flags, criteria=crit)
    per = np.empty(len(dets))
    for i, (o, p, r, t) in enumerate(zip(obj, img, rvecs, tvecs)):
        proj, _ = cv2.projectPoints(o, r, t, K, dist)
        per[i] = np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - p) ** 2, axis=1)))
    return rms, K, dist.reshape(-1)[:5], np.array(rvecs).reshape(-1, 3), np.array(tvecs).reshape(-1, 3), per


def calibrate_intrinsics(detections: list[Detection], spec: BoardSpec, size,
                         min_views: int = 5, reject_factor: float = 3.0, reject_px: float = 1.0,
                         max_views: int = 40, flags: int = 0, source="") -> IntrinsicsResult:
    """Calibrate K and 5 distortion terms from board detections.

    Views whose own RMS exceeds both ``reject_px`` and ``reject_factor`` times
    the median are dropped and the fit is repeated (at most 3 rounds).

    Parameters
    ----------
    detections : list of Detection
    spec : BoardSpec
    size : (W, H) image size, px
    min_views : int
        Fewer usable views raise :class:`Pop3dError`.

    Returns
    -------
    IntrinsicsResult
    """
    if len(detections) < min_views:
        raise Pop3dError(f"{source or 'input'}: board found in {len(detections)} image(s), "
                         f"need at least {min_views}; check --squares, --dictionary and --legacy")
    obj_all = spec.corners_mm
    views = select_views(detections, size, max_views)
    chosen = {id(d) for d in views}
    skipped = [d.name for d in detections if id(d) not in chosen]
    rejected = {}
    for _ in range(3):
        rms, K, dist, rvecs, tvecs, per = _calibrate_once(views, obj_all, size, flags)
        bad = (per > reject_px) & (per > reject_factor * np.median(per))
        if not bad.any() or len(views) - bad.sum() < min_views:
            break
        for d, e in zip(views, per):
            if e > reject_px and e > reject_factor * np.median(per):
                rejected[d.name] = f"reprojection RMS {e:.2f} px"
        views = [d for d, b in zip(views, bad) if not b]
    pts = np.concatenate([d.corners_px for d in views])
    cover = float((coverage_grid(pts, size) > 0).mean())
    return IntrinsicsResult(K=K, dist=np.asarray(dist, dtype=np.float64), size=tuple(int(s) for s in size),
                            rms=float(rms), used=[d.name for d in views], per_image_rms=per,
                            rejected=rejected, skipped=skipped, coverage=cover, rvecs=rvecs, tvecs=tvecs)
