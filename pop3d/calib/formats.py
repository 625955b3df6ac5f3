"""Calibration importers and exporters.

Every reader returns ``list[pop3d.camera.Camera]`` in pop3d's convention
(OpenCV: world -> camera ``X_cam = R X + t`` in mm, pixel centres at integer
coordinates, ``K`` upper triangular with optional skew ``K[0, 1]``, distortion
``k1, k2, p1, p2, k3``). What each format stores, and what is converted:

* **Anipose** ``calibration.toml`` (aniposelib ``CameraGroup.dump``): one table
  per camera with ``name``, ``size`` [W, H], ``matrix`` (K), ``distortions``,
  ``rotation`` (Rodrigues vector) and ``translation``; already OpenCV's
  convention. Translation is in the unit of the board used (mm if the square
  size was given in mm); nothing is converted. Cameras with ``fisheye = true``
  (aniposelib's ``FisheyeCamera``, OpenCV's ``cv2.fisheye`` model with 4
  coefficients) are refused with a clear error: pop3d's camera model is the
  pinhole + radial/tangential one, and reading them as pinhole cameras would
  be off by pixels (convert never drops the flag silently).
* **OpenCV YAML/XML** (``cv2.FileStorage``): per camera ``camera_matrix``,
  ``distortion_coefficients``, ``rvec`` (or a 3x3 ``R``), ``tvec``,
  ``image_width``, ``image_height``; one camera at the top level (as written
  by OpenCV's calibration sample) or one map per camera. OpenCV convention.
* **Label3D / DANNCE** ``.mat``: a cell array ``params`` (or ``camParams``) of
  structs with ``K``, ``RDistort`` [k1 k2 (k3)], ``TDistort`` [p1 p2], ``r``,
  ``t``, in MATLAB's convention: row vectors (``x_cam = X r + t``, so
  ``R = r'``), ``K`` transposed (``K_opencv = K'``, skew at ``K(2,1)``) and a
  1-based principal point (``c_opencv = c_matlab - 1``). The image size is not
  stored: pass ``size``.
* **3D-POP pickles** (``CalibrationInfo/<T>-CamN-Intrinsics.p`` and
  ``-Extrinsics.p``): OpenCV convention, via :mod:`pop3d.io.calibration`.
"""

from __future__ import annotations

import io
import re
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from pop3d.atomic import atomic_write, write_text
from pop3d.camera import Camera
from pop3d.errors import FormatError, Pop3dError
from pop3d.io.calibration import DEFAULT_SIZE, read_extrinsics, read_intrinsics, write_camera_pickles
from pop3d.names import check_name

__all__ = ["read_calibration", "write_calibration", "read_anipose_toml", "write_anipose_toml",
           "read_opencv_yaml", "write_opencv_yaml", "read_label3d_mat", "write_label3d_mat",
           "read_dataset_pickles", "write_dataset_pickles"]


# ----------------------------------------------------------------------------- dispatch
def read_calibration(path: str | Path, size=None) -> list[Camera]:
    """Read cameras from any supported file (by suffix) or a ``CalibrationInfo`` folder."""
    path = Path(path)
    if path.is_dir():
        return read_dataset_pickles(path, size)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return read_anipose_toml(path)
    if suffix in (".yaml", ".yml", ".xml"):
        return read_opencv_yaml(path)
    if suffix == ".mat":
        return read_label3d_mat(path, size)
    raise Pop3dError(f"{path}: unknown calibration format (use .toml, .yaml, .xml, .mat or a CalibrationInfo folder)")


def write_calibration(path: str | Path, cameras, prefix: str = "T", error: float | None = None) -> list[Path]:
    """Write cameras in the format given by the suffix (a folder: dataset pickles)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return [write_anipose_toml(path, cameras, error)]
    if suffix in (".yaml", ".yml", ".xml"):
        return [write_opencv_yaml(path, cameras)]
    if suffix == ".mat":
        return [write_label3d_mat(path, cameras)]
    if suffix == "":
        return write_dataset_pickles(path, cameras, prefix)
    raise Pop3dError(f"{path}: unknown calibration format (use .toml, .yaml, .xml, .mat or a folder)")


def _camera_names(cameras) -> list[str]:
    return [c.name or f"Cam{i + 1}" for i, c in enumerate(cameras)]


# ----------------------------------------------------------------------------- Anipose
def read_anipose_toml(path: str | Path) -> list[Camera]:
    """Cameras from an Anipose ``calibration.toml`` (tables with a ``matrix``)."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise FormatError(path, "file not found") from None
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(path, f"not valid TOML: {exc}") from None
    cams = []
    for key, tab in doc.items():
        if not isinstance(tab, dict) or "matrix" not in tab:
            continue
        if tab.get("fisheye", False) is not False:
            raise FormatError(path, "a fisheye camera (fisheye = true, OpenCV's cv2.fisheye model): "
                                    "pop3d supports pinhole cameras with k1, k2, p1, p2, k3 distortion "
                                    "only; calibrate without fisheye", column=key)
        try:
            K = np.asarray(tab["matrix"], dtype=np.float64)
            dist = np.asarray(tab.get("distortions", [0.0] * 5), dtype=np.float64)
            rvec = np.asarray(tab.get("rotation", [0.0] * 3), dtype=np.float64)
            tvec = np.asarray(tab.get("translation", [0.0] * 3), dtype=np.float64)
            size = tab["size"]
            cams.append(Camera(K, dist, rvec, tvec, (int(size[0]), int(size[1])), str(tab.get("name", key))))
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            raise FormatError(path, f"bad camera table: {exc}", column=key) from None
    if not cams:
        raise FormatError(path, "no camera table (a table with 'matrix', 'distortions', 'size')")
    return cams


def write_anipose_toml(path: str | Path, cameras, error: float | None = None, extra: dict | None = None) -> Path:
    """Write cameras as an Anipose ``calibration.toml`` (tables ``cam_0`` ...)."""
    doc = {}
    for i, (cam, name) in enumerate(zip(cameras, _camera_names(cameras))):
        doc[f"cam_{i}"] = {
            "name": name, "size": [int(cam.size[0]), int(cam.size[1])],
            "matrix": cam.K.tolist(), "distortions": cam.dist.tolist(),
            "rotation": cam.rvec.tolist(), "translation": cam.tvec.tolist(),
        }
    meta = {"adjusted": False, "units": "mm", "convention": "opencv world->camera"}
    if error is not None:
        meta["error"] = float(error)
    meta.update(extra or {})
    doc["metadata"] = meta
    return write_text(path, tomli_w.dumps(doc))


# ----------------------------------------------------------------------------- OpenCV
_K_KEYS = ("camera_matrix", "cameraMatrix", "K")
_D_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "dist", "D")


def _node_mat(node, keys):
    for k in keys:
        sub = node.getNode(k)
        if not sub.empty():
            return sub.mat()
    return None


def _read_cv_camera(path, node, name) -> Camera:
    K = _node_mat(node, _K_KEYS)
    if K is None:
        raise FormatError(path, "no camera_matrix", column=name)
    dist = _node_mat(node, _D_KEYS)
    rvec = _node_mat(node, ("rvec", "rotation"))
    R = _node_mat(node, ("R", "rotation_matrix"))
    if rvec is None and R is not None:
        import cv2  # deferred: +0.1 s on `pop3d --help` (the CLI imports this module)

        rvec = cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0]
    tvec = _node_mat(node, ("tvec", "T", "translation"))
    w, h = node.getNode("image_width").real(), node.getNode("image_height").real()
    return Camera(K, np.zeros(5) if dist is None else dist, np.zeros(3) if rvec is None else rvec,
                  np.zeros(3) if tvec is None else tvec, (int(w), int(h)), name)


def read_opencv_yaml(path: str | Path) -> list[Camera]:
    """Cameras from an OpenCV FileStorage YAML/XML file (one camera or one map per camera)."""
    import cv2  # deferred: +0.1 s on `pop3d --help` (the CLI imports this module)

    path = Path(path)
    if not path.exists():
        raise FormatError(path, "file not found")
    # OpenCV's parser reports damage as cv2.error or as SystemError ("returned a result
    # with an exception set"), from the constructor or from any node access
    bad = (cv2.error, SystemError, ValueError, TypeError, OverflowError)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except bad as exc:
        raise FormatError(path, f"not an OpenCV YAML/XML file ({_first_line(exc)})") from None
    try:
        root = fs.root()
        if _node_mat(root, _K_KEYS) is not None:
            return [_read_cv_camera(path, root, check_name(path.stem, "camera", path))]
        cams = [_read_cv_camera(path, root.getNode(k), check_name(k, "camera", path)) for k in root.keys()
                if root.getNode(k).isMap() and _node_mat(root.getNode(k), _K_KEYS) is not None]
    except bad as exc:
        raise FormatError(path, f"not a valid OpenCV camera file ({_first_line(exc)})") from None
    finally:
        fs.release()
    if not cams:
        raise FormatError(path, "no camera (a map with camera_matrix)")
    return cams


def write_opencv_yaml(path: str | Path, cameras) -> Path:
    """Write one FileStorage map per camera (``.yaml`` or ``.xml``)."""
    import cv2  # deferred: +0.1 s on `pop3d --help` (the CLI imports this module)

    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
    for cam, name in zip(cameras, _camera_names(cameras)):
        fs.startWriteStruct(re.sub(r"\W", "_", name), cv2.FILE_NODE_MAP)
        fs.write("image_width", int(cam.size[0]))
        fs.write("image_height", int(cam.size[1]))
        fs.write("camera_matrix", cam.K)
        fs.write("distortion_coefficients", cam.dist.reshape(1, -1))
        fs.write("rvec", cam.rvec.reshape(3, 1))
        fs.write("tvec", cam.tvec.reshape(3, 1))
        fs.endWriteStruct()
    fs.release()
    with atomic_write(path, "wb") as fh:
        fh.write(tmp.read_bytes())
    tmp.unlink()
    return path


# ----------------------------------------------------------------------------- Label3D / DANNCE
def _from_matlab(path, s, size, name) -> Camera:
    import cv2  # deferred: +0.1 s on `pop3d --help` (the CLI imports this module)

    def get(key, default=None):
        if key in s:
            return np.asarray(s[key], dtype=np.float64).squeeze()
        if default is None:
            raise FormatError(path, f"camera struct has no field {key!r}", column=name)
        return np.asarray(default, dtype=np.float64)

    Km = get("K").reshape(3, 3)
    K = Km.T.copy()
    K[0, 2] -= 1.0  # MATLAB's first pixel centre is (1, 1)
    K[1, 2] -= 1.0
    radial = np.atleast_1d(get("RDistort", [0, 0]))
    tang = np.atleast_1d(get("TDistort", [0, 0]))
    k3 = radial[2] if radial.size > 2 else 0.0
    dist = np.array([radial[0], radial[1], tang[0], tang[1], k3])
    R = get("r").reshape(3, 3).T
    t = get("t").reshape(3)
    rvec = cv2.Rodrigues(R)[0]
    return Camera(K, dist, rvec, t, size or (0, 0), name)


def read_label3d_mat(path: str | Path, size=None) -> list[Camera]:
    """Cameras from a Label3D/DANNCE ``.mat`` (``params``/``camParams`` cell, or one struct's fields).

    Parameters
    ----------
    size : (W, H), optional
        Image size (not stored in these files); (0, 0) if not given.
    """
    import scipy.io  # deferred: +0.5 s, only for .mat files

    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "file not found")
    try:
        mat = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)
    except Exception as exc:  # noqa: BLE001 - scipy's MAT parser fails on damaged files with
        # MatReadError, ValueError, IndexError, even UnboundLocalError: all mean "not readable"
        raise FormatError(path, f"not a readable MATLAB file ({type(exc).__name__}: {_first_line(exc)})") from None
    try:
        names = [str(n) for n in np.atleast_1d(mat.get("camnames", []))]
        for key in ("params", "camParams"):
            if key in mat:
                cells = np.atleast_1d(mat[key])
                return [_from_matlab(path, vars(c) if not isinstance(c, dict) else c, size,
                                     check_name(names[i] if i < len(names) else f"Cam{i + 1}", "camera", path,
                                                column="camnames"))
                        for i, c in enumerate(cells)]
        if "K" in mat:
            return [_from_matlab(path, mat, size, check_name(path.stem, "camera", path))]
    except (ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
        raise FormatError(path, f"not a Label3D/DANNCE camera file ({type(exc).__name__}: {_first_line(exc)})") \
            from None
    raise FormatError(path, "no 'params'/'camParams' cell and no 'K' variable")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:200] if text else type(exc).__name__


def write_label3d_mat(path: str | Path, cameras) -> Path:
    """Write a Label3D/DANNCE ``.mat``: ``params`` cell of structs + ``camnames`` (MATLAB convention)."""
    import scipy.io  # deferred: +0.5 s, only for .mat files

    cells = np.empty(len(cameras), dtype=object)
    for i, cam in enumerate(cameras):
        Km = cam.K.copy()
        Km[0, 2] += 1.0
        Km[1, 2] += 1.0
        d = np.zeros(5)
        d[: min(5, cam.dist.size)] = cam.dist[:5]
        cells[i] = {"K": Km.T, "RDistort": d[[0, 1, 4]].reshape(1, 3), "TDistort": d[[2, 3]].reshape(1, 2),
                    "r": cam.R.T, "t": cam.tvec.reshape(1, 3)}
    buf = io.BytesIO()
    scipy.io.savemat(buf, {"params": cells, "camnames": np.array(_camera_names(cameras), dtype=object)})
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
    return Path(path)


# ----------------------------------------------------------------------------- dataset pickles
def read_dataset_pickles(folder: str | Path, size=None) -> list[Camera]:
    """Cameras from ``<T>-CamN-Intrinsics.p`` / ``-Extrinsics.p`` pairs in a folder (CamN order)."""
    folder = Path(folder)
    found = {}
    for p in folder.glob("*-Intrinsics.p"):
        m = re.search(r"(Cam(\d+))-Intrinsics\.p$", p.name)
        if m:
            found[int(m.group(2))] = (m.group(1), p)
    if not found:
        raise FormatError(folder, "no <T>-CamN-Intrinsics.p files in this folder")
    cams = []
    for n in sorted(found):
        name, ip = found[n]
        K, dist = read_intrinsics(ip)
        ep = ip.with_name(ip.name.replace("-Intrinsics.p", "-Extrinsics.p"))
        rvec, tvec = read_extrinsics(ep) if ep.exists() else (np.zeros(3), np.zeros(3))
        cams.append(Camera(K, dist, rvec, tvec, size or DEFAULT_SIZE, name))
    return cams


def write_dataset_pickles(folder: str | Path, cameras, prefix: str = "T") -> list[Path]:
    """Write ``<prefix>-CamN-Intrinsics.p`` and ``-Extrinsics.p`` per camera (published shapes)."""
    folder = Path(folder)
    out = []
    for i, cam in enumerate(cameras):
        name = cam.name if re.fullmatch(r"Cam\d+", cam.name or "") else f"Cam{i + 1}"
        ip, ep = folder / f"{prefix}-{name}-Intrinsics.p", folder / f"{prefix}-{name}-Extrinsics.p"
        write_camera_pickles(cam, ip, ep)
        out += [ip, ep]
    return out
