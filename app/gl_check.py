"""Check the system libraries Qt and VTK load at run time, before importing Qt.

A bare Debian/Ubuntu lacks some of them; without this check Qt aborts with a
message about platform plugins, and VTK segfaults. :func:`check_system` names
the Debian packages to install instead. :func:`configure_vtk` picks a VTK
render window that works on the chosen Qt platform (see
``../shared/reference/headless-qt-vtk.md``: under ``QT_QPA_PLATFORM=offscreen``
VTK must use OSMesa, and forcing OSMesa without ``libosmesa6`` segfaults).

This module imports neither Qt nor VTK.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass, field

__all__ = ["SystemCheck", "check_system", "configure_vtk", "qt_platform", "CORE_LIBS", "XCB_LIBS"]

#: (soname, Debian package) that QtGui needs on every platform.
CORE_LIBS = (
    ("libglib-2.0.so.0", "libglib2.0-0"),
    ("libGL.so.1", "libgl1"),
    ("libEGL.so.1", "libegl1"),
    ("libfontconfig.so.1", "libfontconfig1"),
    ("libxkbcommon.so.0", "libxkbcommon0"),
    ("libdbus-1.so.3", "libdbus-1-3"),
)
#: what the Qt ``xcb`` platform plugin needs in addition (Qt >= 6.5).
XCB_LIBS = (
    ("libxcb-cursor.so.0", "libxcb-cursor0"),
    ("libxcb-icccm.so.4", "libxcb-icccm4"),
    ("libxcb-image.so.0", "libxcb-image0"),
    ("libxcb-keysyms.so.1", "libxcb-keysyms1"),
    ("libxcb-render-util.so.0", "libxcb-render-util0"),
    ("libxcb-shape.so.0", "libxcb-shape0"),
    ("libxcb-xkb.so.1", "libxcb-xkb1"),
    ("libxkbcommon-x11.so.0", "libxkbcommon-x11-0"),
)
OSMESA = ("libOSMesa.so.8", "libosmesa6")


@dataclass
class SystemCheck:
    """Result of :func:`check_system`.

    Attributes
    ----------
    platform : str
        The Qt platform that will be used (``xcb``, ``offscreen``, ``wayland``...).
    missing : list of (soname, package)
        Libraries that could not be loaded.
    problems : list of str
        Other reasons the app cannot start (e.g. no display).
    """

    platform: str
    missing: list[tuple[str, str]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when the app can start."""
        return not self.missing and not self.problems

    def message(self) -> str:
        """A user-facing explanation with the install command."""
        lines = []
        if self.missing:
            pkgs = " ".join(sorted({p for _, p in self.missing}))
            libs = ", ".join(s for s, _ in self.missing)
            lines.append(f"pop3d-app: missing system libraries for Qt platform '{self.platform}': {libs}")
            lines.append(f"  install them with:  sudo apt-get install {pkgs}")
        lines.extend(f"pop3d-app: {p}" for p in self.problems)
        return "\n".join(lines)


def _loadable(soname: str) -> bool:
    try:
        ctypes.CDLL(soname)
    except OSError:
        return False
    return True


def qt_platform(env=None) -> str:
    """The Qt platform plugin Qt will pick (``QT_QPA_PLATFORM`` or the session's)."""
    env = os.environ if env is None else env
    explicit = env.get("QT_QPA_PLATFORM", "").split(":")[0].strip()
    if explicit:
        return explicit
    if env.get("WAYLAND_DISPLAY") and not env.get("DISPLAY"):
        return "wayland"
    return "xcb"


def check_system(env=None, loadable=_loadable) -> SystemCheck:
    """Check that Qt can start on this system.

    Parameters
    ----------
    env : mapping, optional
        Environment (default ``os.environ``).
    loadable : callable(str) -> bool
        Library probe (replaceable in tests).
    """
    env = os.environ if env is None else env
    check = SystemCheck(qt_platform(env))
    libs = CORE_LIBS + (XCB_LIBS if check.platform == "xcb" else ())
    check.missing = [(s, p) for s, p in libs if not loadable(s)]
    if check.platform == "xcb" and not env.get("DISPLAY"):
        check.problems.append(
            "no X display (DISPLAY is not set). On a headless machine run it under "
            "xvfb-run -a -s '-screen 0 1920x1080x24' (package xvfb), or set QT_QPA_PLATFORM=offscreen "
            "(then the 3D panel needs libosmesa6).")
    return check


def configure_vtk(env=None, loadable=_loadable) -> tuple[bool, str]:
    """Choose a VTK render window for the Qt platform; call before any VTK window exists.

    Returns
    -------
    ok : bool
        False when the 3D panel cannot render on this platform.
    reason : str
        Why not (with the package to install), or "".
    """
    env = os.environ if env is None else env
    if qt_platform(env) != "offscreen":
        return True, ""
    if env.get("VTK_DEFAULT_OPENGL_WINDOW") == "vtkOSOpenGLRenderWindow" or loadable(OSMESA[0]):
        env["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkOSOpenGLRenderWindow"
        return True, ""
    return False, ("the 3D panel needs OSMesa under QT_QPA_PLATFORM=offscreen: "
                   f"sudo apt-get install {OSMESA[1]} (or run under xvfb-run)")
