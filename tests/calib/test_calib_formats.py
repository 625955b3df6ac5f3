"""Calibration importers/exporters: round trips and the conventions they convert from."""

import numpy as np
import pytest
import scipy.io

from pop3d.calib import formats
from pop3d.camera import Camera
from pop3d.errors import FormatError, Pop3dError


def _cams(skew=0.0):
    K1 = np.array([[2595.1, skew, 1888.8], [0, 2584.2, 1070.1], [0, 0, 1]])
    K2 = np.array([[2610.7, skew, 1876.9], [0, 2619.6, 1064.7], [0, 0, 1]])
    d = np.array([0.035, -0.064, -0.0029, -0.0026, 0.050])
    return [Camera(K1, d, [2.079, 0.627, -0.373], [-112.5, -392.2, 3475.9], (3840, 2160), "Cam1"),
            Camera(K2, d * 0.9, [1.9, -0.6, 0.4], [120.0, -380.0, 3400.0], (3840, 2160), "Cam2")]


def _same(a, b):
    assert a.name == b.name and a.size == b.size
    np.testing.assert_allclose(a.K, b.K, atol=1e-9)
    np.testing.assert_allclose(a.dist[:5], b.dist[:5], atol=1e-12)
    X = np.array([[100.0, -200.0, 300.0], [-800, 900, 50]])
    np.testing.assert_allclose(a.project(X), b.project(X), atol=1e-6)


@pytest.mark.parametrize("suffix", [".toml", ".yaml", ".xml", ".mat", ""])
def test_round_trip(tmp_path, suffix):
    cams = _cams(skew=0.7 if suffix == ".mat" else 0.0)
    out = tmp_path / f"calib{suffix}"
    formats.write_calibration(out, cams, prefix="T")
    back = formats.read_calibration(out, size=(3840, 2160))
    assert len(back) == 2
    for a, b in zip(cams, back):
        _same(a, b)


def test_label3d_matlab_convention(tmp_path):
    """A Label3D struct projects, MATLAB-style (row vectors, K', 1-based), where pop3d's camera does."""
    fx, fy, s, cx, cy = 2600.0, 2590.0, 1.3, 1900.0, 1080.0   # MATLAB values (1-based centre)
    r = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, 0.8, -0.6], [0, 0.6, 0.8]])
    t = np.array([10.0, -20.0, 3000.0])
    k1, k2, p1, p2 = -0.05, 0.01, 0.001, -0.002
    Km = np.array([[fx, 0, 0], [s, fy, 0], [cx, cy, 1]])
    scipy.io.savemat(tmp_path / "l3d.mat", {"params": np.array([{"K": Km, "RDistort": [k1, k2], "TDistort": [p1, p2],
                                                                  "r": r, "t": t}], dtype=object)})
    cam = formats.read_label3d_mat(tmp_path / "l3d.mat", size=(3840, 2160))[0]
    X = np.array([[150.0, -80.0, 200.0]])
    xc = X @ r + t
    x, y = xc[0, 0] / xc[0, 2], xc[0, 1] / xc[0, 2]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 ** 2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    uv_matlab = np.array([xd, yd, 1.0]) @ Km
    np.testing.assert_allclose(cam.project(X)[0], uv_matlab[:2] - 1.0, atol=1e-6)


def test_anipose_file_from_aniposelib(tmp_path):
    text = """[cam_0]
name = "A"
size = [ 1280, 720,]
matrix = [ [ 1000.0, 0.0, 640.0,], [ 0.0, 1000.0, 360.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.1, 0.01, 0.0, 0.0, 0.0,]
rotation = [ 0.1, 0.2, 0.3,]
translation = [ 10.0, 20.0, 30.0,]

[metadata]
adjusted = false
error = 0.4
"""
    (tmp_path / "calibration.toml").write_text(text)
    cam = formats.read_anipose_toml(tmp_path / "calibration.toml")[0]
    assert cam.name == "A" and cam.size == (1280, 720) and cam.tvec.tolist() == [10, 20, 30]


def test_bad_files(tmp_path):
    (tmp_path / "x.toml").write_text("a = [")
    with pytest.raises(FormatError, match="not valid TOML"):
        formats.read_calibration(tmp_path / "x.toml")
    (tmp_path / "y.toml").write_text("[metadata]\nerror = 1\n")
    with pytest.raises(FormatError, match="no camera table"):
        formats.read_calibration(tmp_path / "y.toml")
    (tmp_path / "z.mat").write_bytes(b"garbage" * 40)
    with pytest.raises(FormatError, match="z.mat"):
        formats.read_calibration(tmp_path / "z.mat")
    with pytest.raises(Pop3dError, match="unknown calibration format"):
        formats.read_calibration(tmp_path / "calib.json")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FormatError, match="Intrinsics.p"):
        formats.read_calibration(tmp_path / "empty")


def test_anipose_fisheye_is_refused_clearly(tmp_path):
    """aniposelib's FisheyeCamera tables (``fisheye = true``): never read as pinhole cameras."""
    from pathlib import Path

    path = Path(__file__).parents[1] / "data" / "anipose_fisheye_calibration.toml"
    with pytest.raises(FormatError, match=r"column 'cam_0': a fisheye camera \(fisheye = true"):
        formats.read_calibration(path)
    text = path.read_text().replace("fisheye = true", "fisheye = false")
    (tmp_path / "pinhole.toml").write_text(text)
    assert [c.name for c in formats.read_calibration(tmp_path / "pinhole.toml")] == ["A", "B"]


def test_convert_refuses_fisheye_with_exit_2(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    src = Path(__file__).parents[1] / "data" / "anipose_fisheye_calibration.toml"
    r = subprocess.run([sys.executable, "-m", "pop3d", "calibrate", "convert", str(src), str(tmp_path / "o.yaml")],
                       capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "fisheye" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.yaml").exists()


def test_anipose_toml_round_trip_is_exact(tmp_path):
    cams = _cams()
    cams[0] = Camera(cams[0].K, cams[0].dist, [0.1 + 0.2, 1 / 3, -2e-17], [1e-300, 3475.123456789012, -0.0],
                     (3840, 2160), "Cam1")
    formats.write_anipose_toml(tmp_path / "a.toml", cams, error=0.123456789)
    back = formats.read_anipose_toml(tmp_path / "a.toml")
    for a, b in zip(cams, back):
        for f in ("K", "dist", "rvec", "tvec"):
            assert np.array_equal(getattr(a, f), getattr(b, f))
    formats.write_anipose_toml(tmp_path / "b.toml", back, error=0.123456789)
    assert (tmp_path / "a.toml").read_text() == (tmp_path / "b.toml").read_text()


def test_anipose_toml_not_utf8(tmp_path):
    (tmp_path / "c.toml").write_bytes(b"[cam_0]\nname = \"\xff\"\n")
    with pytest.raises(FormatError, match="not UTF-8"):
        formats.read_calibration(tmp_path / "c.toml")
