"""app.gl_check: missing system libraries name their Debian packages; VTK backend choice."""

import subprocess
import sys
from pathlib import Path

from app.gl_check import CORE_LIBS, OSMESA, XCB_LIBS, check_system, configure_vtk, qt_platform

REPO = Path(__file__).resolve().parents[2]


def test_all_present_is_ok():
    chk = check_system({"DISPLAY": ":1"}, loadable=lambda s: True)
    assert chk.ok and chk.platform == "xcb" and chk.message() == ""


def test_missing_libraries_name_packages():
    gone = {"libGL.so.1", "libxcb-cursor.so.0"}
    chk = check_system({"DISPLAY": ":1"}, loadable=lambda s: s not in gone)
    assert not chk.ok
    msg = chk.message()
    assert "libGL.so.1" in msg and "libxcb-cursor.so.0" in msg
    assert "sudo apt-get install libgl1 libxcb-cursor0" in msg


def test_offscreen_does_not_need_xcb():
    xcb = {s for s, _ in XCB_LIBS}
    chk = check_system({"QT_QPA_PLATFORM": "offscreen"}, loadable=lambda s: s not in xcb)
    assert chk.ok and chk.platform == "offscreen"


def test_no_display_is_explained():
    chk = check_system({}, loadable=lambda s: True)
    assert not chk.ok and "xvfb-run" in chk.message()


def test_configure_vtk():
    env = {"QT_QPA_PLATFORM": "offscreen"}
    ok, why = configure_vtk(env, loadable=lambda s: False)
    assert not ok and OSMESA[1] in why and "VTK_DEFAULT_OPENGL_WINDOW" not in env
    ok, why = configure_vtk(env, loadable=lambda s: True)
    assert ok and env["VTK_DEFAULT_OPENGL_WINDOW"] == "vtkOSOpenGLRenderWindow"
    env = {"DISPLAY": ":1"}
    assert configure_vtk(env, loadable=lambda s: False) == (True, "")
    assert "VTK_DEFAULT_OPENGL_WINDOW" not in env


def test_platform_detection():
    assert qt_platform({"QT_QPA_PLATFORM": "offscreen:fontengine=freetype"}) == "offscreen"
    assert qt_platform({"WAYLAND_DISPLAY": "wayland-0"}) == "wayland"
    assert qt_platform({"DISPLAY": ":0"}) == "xcb"
    assert len(CORE_LIBS) >= 6


def test_app_exits_with_message_without_display(tmp_path):
    """No display and no offscreen platform: a message and exit code 3, not a Qt abort."""
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "app", "--demo"], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, r.stderr
    assert "xvfb-run" in r.stderr and "Traceback" not in r.stderr
