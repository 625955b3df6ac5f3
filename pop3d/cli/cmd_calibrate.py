"""``pop3d calibrate intrinsics|extrinsics|convert``: camera calibration."""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import numpy as np

from pop3d.errors import Pop3dError
from pop3d.names import camera_name

from ..calib.formats import read_calibration, write_calibration
from ..mocap.importers import read_mocap
from ..calib.plots import plot_extrinsics, plot_intrinsics
from ..camera import Camera
from ..errors import FormatError
from ..io.calibration import read_intrinsics, read_sync
from ..pickles import dump_pickle
from ..progress import progress_bar as tqdm  # only on a terminal
from . import print_json, size_type

__all__ = ["register"]


def register(subparsers) -> None:
    """Add ``calibrate`` with its ``intrinsics``, ``extrinsics`` and ``convert`` sub-commands."""
    p = subparsers.add_parser("calibrate", help="camera intrinsics (ChArUco), extrinsics (PnP), format conversion",
                              description="Calibrate cameras and convert calibration files.")
    sub = p.add_subparsers(dest="calib_command", metavar="STEP", required=True)
    _register_intrinsics(sub)
    _register_extrinsics(sub)
    _register_convert(sub)


# ----------------------------------------------------------------------------- intrinsics
def _register_intrinsics(sub) -> None:
    q = sub.add_parser(
        "intrinsics", help="intrinsics from a ChArUco board in a video or an image folder",
        description="Detect a ChArUco board in IMAGES_DIR_OR_VIDEO, keep well-spread views, calibrate "
                    "K and 5 distortion terms (k1 k2 p1 p2 k3), drop views with large errors and write "
                    "the camera to --out (.toml: Anipose table with matrix, distortions, size; .yaml/.xml: "
                    "OpenCV; .mat: Label3D; a folder: dataset pickles).")
    q.add_argument("source", type=Path, metavar="IMAGES_DIR_OR_VIDEO")
    q.add_argument("--squares", default="8x11", help="squares across x down (default 8x11)")
    q.add_argument("--square-mm", type=float, default=24.0, help="square side, mm (default 24)")
    q.add_argument("--marker-mm", type=float, default=18.75, help="marker side, mm (default 18.75)")
    q.add_argument("--dictionary", default="DICT_4X4_1000", help="ArUco dictionary (default DICT_4X4_1000)")
    q.add_argument("--legacy", action="store_true", help="board printed with OpenCV < 4.6 (legacy pattern)")
    q.add_argument("--step", type=int, default=1, help="use every n-th frame/image (default 1)")
    q.add_argument("--max-images", type=int, default=40, help="most views in the fit (default 40)")
    q.add_argument("--min-images", type=int, default=5, help="fewest views accepted (default 5)")
    q.add_argument("--reject-px", type=float, default=1.0,
                   help="drop views above this RMS and 3x the median (default 1.0 px)")
    q.add_argument("--name", help="camera name in the output, e.g. Cam2 (default: from the source's path, "
                                  "board/Cam2/ or T-Cam2.mp4; required when the path names no camera)")
    q.add_argument("--out", type=Path, required=True, help="calibration file to write (e.g. calib.toml)")
    q.add_argument("--pickle", type=Path, help="also write the dataset's Intrinsics pickle here")
    q.add_argument("--plot", type=Path, help="PNG with per-image errors and board coverage")
    q.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    q.set_defaults(func=run_intrinsics)




def run_intrinsics(args) -> int:
    """Detect, calibrate, write; exit code 0."""
    from ..calib import charuco  # cv2: deferred, +0.1 s on `pop3d --help` (-X importtime)

    sx, sy = charuco.parse_squares(args.squares)
    spec = charuco.BoardSpec(sx, sy, args.square_mm, args.marker_mm, args.dictionary, args.legacy)
    if args.step < 1:
        raise Pop3dError("--step must be >= 1")
    name = camera_name(args.name, args.source) if args.source.exists() else None  # missing: said below
    with tqdm(desc="detecting board", unit="img", file=sys.stderr, disable=None) as bar:
        dets, size, n = charuco.detect_source(args.source, spec, args.step, bar)
    res = charuco.calibrate_intrinsics(dets, spec, size, min_views=args.min_images, reject_px=args.reject_px,
                                       max_views=args.max_images, source=args.source)
    cam = Camera(res.K, res.dist, np.zeros(3), np.zeros(3), res.size, name or "")
    written = write_calibration(args.out, [cam], error=res.rms)
    if args.pickle:
        dump_pickle((res.K.copy(), res.dist.reshape(1, 5).copy()), args.pickle)
        written.append(args.pickle)
    if args.plot:
        plot_intrinsics(res, dets, args.plot)
    summary = {**res.summary(), "n_looked_at": n, "n_detected": len(dets), "board": dict(vars(spec)),
               "written": [str(p) for p in written]}
    if args.json:
        print_json(summary)
    else:
        print(f"board found in {len(dets)}/{n} images: {len(res.used)} used, {len(res.rejected)} rejected "
              f"for their error, {len(res.skipped)} skipped as similar to others")
        for name, why in res.rejected.items():
            print(f"  rejected {name}: {why}")
        print(f"RMS {res.rms:.3f} px; fx {res.K[0, 0]:.2f} fy {res.K[1, 1]:.2f} cx {res.K[0, 2]:.2f} "
              f"cy {res.K[1, 2]:.2f}; coverage {100 * res.coverage:.0f}%")
        print("wrote " + ", ".join(str(p) for p in written))
    return 0


# ----------------------------------------------------------------------------- extrinsics
def _register_extrinsics(sub) -> None:
    q = sub.add_parser(
        "extrinsics", help="camera pose from clicked mo-cap markers or a 2D-3D CSV (PnP + RANSAC)",
        description="Find a camera's pose from 2D-3D correspondences: either --points CSV "
                    "(u_px,v_px,x_mm,y_mm,z_mm) or --clicks CSV (frame,u_px,v_px) of one marker "
                    "(--marker) whose 3D positions come from --mocap through --sync.")
    q.add_argument("--intrinsics", type=Path, required=True, help="calibration with this camera's K (any format)")
    q.add_argument("--camera", help="camera name inside --intrinsics (default: the first)")
    q.add_argument("--points", type=Path, help="2D-3D correspondences CSV")
    q.add_argument("--clicks", type=Path, help="clicks CSV: frame,u_px,v_px")
    q.add_argument("--mocap", type=Path, help="mo-cap file (Vicon CSV, C3D, Raw3DTrackingData.csv)")
    q.add_argument("--marker", help="marker label in the mo-cap file (e.g. 452_0107:bp1)")
    q.add_argument("--sync", type=Path, help="this camera's SyncArray pickle")
    q.add_argument("--ransac-px", type=float, default=8.0, help="RANSAC inlier threshold (default 8 px)")
    q.add_argument("--size", type=size_type, help="image size WxH if the intrinsics file has none")
    q.add_argument("--out", type=Path, required=True, help="calibration file to write (any format)")
    q.add_argument("--plot", type=Path, help="PNG with errors per click and their spread")
    q.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    q.set_defaults(func=run_extrinsics)


def _pick_camera(cams, name, path):
    if name is None:
        return cams[0]
    for c in cams:
        if c.name == name:
            return c
    raise Pop3dError(f"{path}: no camera {name!r} (have {', '.join(c.name for c in cams)})")


def run_extrinsics(args) -> int:
    """Solve PnP, write the camera; exit code 0."""
    from ..calib import extrinsics  # cv2: deferred, +0.1 s on `pop3d --help` (-X importtime)

    cam = _pick_camera(read_calibration(args.intrinsics, args.size),
                       args.camera, args.intrinsics)
    volume = None
    if args.points:
        px, X, _ = extrinsics.read_correspondences_csv(args.points)
    elif args.clicks and args.mocap and args.marker and args.sync:
        frames, px = _read_clicks(args.clicks)
        mocap = read_mocap(args.mocap)
        if args.marker not in mocap.labels:
            raise Pop3dError(f"{args.mocap}: no marker {args.marker!r}")
        X = extrinsics.points_from_mocap(mocap, args.marker, read_sync(args.sync), frames)
        volume = mocap.points[:, mocap.index(args.marker)]
    else:
        raise Pop3dError("give --points CSV, or --clicks with --mocap, --marker and --sync")
    res = extrinsics.solve_extrinsics(X, px, cam.K, cam.dist, cam.size, args.ransac_px, volume)
    out = res.camera(cam)
    written = write_calibration(args.out, [out], error=res.rms_px)
    if args.plot:
        plot_extrinsics(res, px, cam.size, args.plot)
    if args.json:
        print_json({**res.summary(), "written": [str(p) for p in written]})
    else:
        c = res.center
        print(f"{res.inliers.sum()}/{res.inliers.size} clicks kept, RMS {res.rms_px:.2f} px; "
              f"centre ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm; image coverage {100 * res.image_coverage:.0f}%")
        print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _read_clicks(path):
    try:
        rows = list(csv.DictReader(Path(path).open(newline="")))
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    try:
        frames = np.array([int(r["frame"]) for r in rows])
        px = np.array([[float(r["u_px"]), float(r["v_px"])] for r in rows])
    except (KeyError, ValueError, TypeError) as exc:
        raise FormatError(path, f"expected columns frame,u_px,v_px with numbers ({exc})") from None
    return frames, px


# ----------------------------------------------------------------------------- convert
def _register_convert(sub) -> None:
    q = sub.add_parser(
        "convert", help="convert between calibration formats",
        description="Read IN (Anipose .toml, OpenCV .yaml/.xml, Label3D/DANNCE .mat, or a CalibrationInfo "
                    "folder of dataset pickles) and write OUT in the format of its suffix (a path without "
                    "suffix = a folder of <prefix>-CamN-Intrinsics.p / -Extrinsics.p).")
    q.add_argument("inp", type=Path, metavar="IN")
    q.add_argument("out", type=Path, metavar="OUT")
    q.add_argument("--size", type=size_type, help="image size WxH for formats that do not store it (.mat, pickles)")
    q.add_argument("--prefix", default="T", help="sequence prefix of pickle names (default T)")
    q.add_argument("--overwrite", action="store_true",
                   help="replace pickles in OUT that hold another camera (a different K)")
    q.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    q.set_defaults(func=run_convert)


def run_convert(args) -> int:
    """Read and write calibrations; exit code 0."""
    cams = read_calibration(args.inp, args.size)
    if args.out.suffix == "":
        check_pickle_targets(args.out, cams, args.prefix, args.overwrite)
    written = write_calibration(args.out, cams, prefix=args.prefix)
    if args.json:
        print_json({"cameras": [c.name for c in cams], "written": [str(p) for p in written]})
    else:
        print(f"{len(cams)} camera(s): {', '.join(c.name for c in cams)} -> " + ", ".join(str(p) for p in written))
    return 0


def check_pickle_targets(folder, cams, prefix: str, overwrite: bool = False) -> None:
    """Refuse to write a pickle folder where two cameras share a name or a camera's pickles hold another camera.

    Cameras of one rig have nearly the same K, so K cannot tell "Cam1 recalibrated"
    from "Cam2 misnamed Cam1": any existing Intrinsics pickle with a different K or
    distortion is refused unless ``overwrite`` (the same content again is fine).

    Raises
    ------
    Pop3dError
        Two input cameras would get the same ``<prefix>-CamN-Intrinsics.p``, or an
        existing one there holds other intrinsics.
    """
    names = [c.name if re.fullmatch(r"Cam\d+", c.name or "") else f"Cam{i + 1}" for i, c in enumerate(cams)]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise Pop3dError(f"{len(cams)} cameras but the names {', '.join(dup)} repeat: each would overwrite "
                         "the other's pickles; name each camera (calibrate intrinsics --name CamN)")
    for name, cam in zip(names, cams):
        path = Path(folder) / f"{prefix}-{name}-Intrinsics.p"
        if overwrite or not path.exists():
            continue
        K_old, d_old = read_intrinsics(path)
        if not (np.allclose(K_old, cam.K, rtol=1e-9, atol=1e-9)
                and np.allclose(d_old.ravel(), np.ravel(cam.dist), rtol=1e-9, atol=1e-12)):
            raise Pop3dError(f"{path}: already holds other intrinsics (fx {K_old[0, 0]:.2f} cx {K_old[0, 2]:.2f}, "
                             f"new {name} fx {cam.K[0, 0]:.2f} cx {cam.K[0, 2]:.2f}); if this is another camera, "
                             "name it (calibrate intrinsics --name CamN); to replace it, pass --overwrite")
