"""Camera names of calibrations: derived from the board source, never a silent Cam1; no overwriting."""

from __future__ import annotations


import numpy as np
import pytest

from pop3d.calib.formats import write_calibration
from pop3d.camera import Camera
from pop3d.names import camera_name
from pop3d.errors import FormatError, Pop3dError
from pop3d.io.calibration import read_intrinsics
from cli_runner import run_command as _cli


@pytest.mark.parametrize("source,name", [
    ("raw/trial/board/Cam2", "Cam2"), ("videos/T-Cam4.mp4", "Cam4"), ("x/camera_3/imgs", "Cam3"),
    ("CAM01", "Cam1"), ("cam2/board/Cam3", "Cam3")])
def test_camera_name_from_source(source, name):
    assert camera_name(None, source) == name


def test_camera_name_given_or_refused():
    assert camera_name("Cam7", "anything") == "Cam7"
    with pytest.raises(Pop3dError, match="names no camera"):
        camera_name(None, "boards/left")
    with pytest.raises(Pop3dError, match="names no camera"):
        camera_name(None, "webcam0")  # Cam0 is not a camera number
    with pytest.raises(FormatError, match="camera name"):
        camera_name("../x", "board/Cam1")


def test_cli_intrinsics_without_name_is_refused(tmp_path):
    src = tmp_path / "views"
    src.mkdir()
    r = _cli("calibrate", "intrinsics", src, "--out", tmp_path / "c.toml")
    assert r.returncode == 2 and "--name" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "c.toml").exists()


def _toml(path, fx, name="Cam1"):
    K = np.array([[fx, 0, 640.0], [0, fx, 360.0], [0, 0, 1]])
    cam = Camera(K, np.array([-0.2, 0.05, 0, 0, 0.0]), np.zeros(3), np.zeros(3), (1280, 720), name)
    write_calibration(path, [cam])
    return path


def test_convert_refuses_to_overwrite_another_camera(tmp_path):
    out = tmp_path / "CalibrationInfo"
    a, b = _toml(tmp_path / "a.toml", 1000.0), _toml(tmp_path / "b.toml", 1003.0)
    assert _cli("calibrate", "convert", a, out).returncode == 0
    assert _cli("calibrate", "convert", a, out).returncode == 0  # the same camera again is fine
    r = _cli("calibrate", "convert", b, out)
    assert r.returncode == 2 and "already holds other intrinsics" in r.stderr and "--overwrite" in r.stderr
    assert read_intrinsics(out / "T-Cam1-Intrinsics.p")[0][0, 0] == 1000.0
    r = _cli("calibrate", "convert", b, out, "--overwrite")
    assert r.returncode == 0, r.stderr
    assert read_intrinsics(out / "T-Cam1-Intrinsics.p")[0][0, 0] == 1003.0
    c2 = _toml(tmp_path / "c2.toml", 1010.0, "Cam2")
    assert _cli("calibrate", "convert", c2, out).returncode == 0
    assert sorted(p.name for p in out.glob("*-Intrinsics.p")) == ["T-Cam1-Intrinsics.p", "T-Cam2-Intrinsics.p"]


def test_convert_refuses_repeated_names(tmp_path):
    K = np.array([[1000.0, 0, 640], [0, 1000, 360], [0, 0, 1]])
    cams = [Camera(K, np.zeros(5), np.zeros(3), np.zeros(3), (1280, 720), "Cam1") for _ in range(2)]
    write_calibration(tmp_path / "two.toml", cams)
    r = _cli("calibrate", "convert", tmp_path / "two.toml", tmp_path / "out")
    assert r.returncode == 2 and "repeat" in r.stderr and not (tmp_path / "out").exists()
