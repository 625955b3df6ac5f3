"""Qt/VTK fixtures of the app tests (a plugin of ``tests/conftest.py`` when PySide6 is installed).

GL: under ``QT_QPA_PLATFORM=offscreen`` VTK is forced to OSMesa when
``libosmesa6`` is present (before any render window exists). Whether an
embedded VTK widget really renders is probed once, in a subprocess (a broken
GL setup can segfault). ``REQUIRE_VTK_GL=1`` (set in CI) turns a missing GL
into a failure instead of a skip.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from app.gl_check import configure_vtk  # (no Qt import)
from pop3d.state.session import Flags, Session
from pop3d.synth import synthesize
from pop3d.synth.builder import walking_sequence
from pop3d.video.testvideo import write_test_video

configure_vtk()

_REPO = Path(__file__).resolve().parents[1]

__all__ = ["vtk_gl", "write_test_videos", "app_window", "app_synth_root", "probe_vtk_gl"]

_PROBE = textwrap.dedent("""
    import sys
    sys.path.insert(0, %r)
    from app.gl_check import configure_vtk
    configure_vtk()
    from PySide6 import QtWidgets
    import vtkmodules.qt
    vtkmodules.qt.PyQtImpl = "PySide6"
    from vtkmodules.qt.QVTKRenderWindowInteractor import QVTKRenderWindowInteractor
    import vtkmodules.vtkRenderingOpenGL2, vtkmodules.vtkInteractionStyle
    from vtkmodules.vtkRenderingCore import vtkRenderer, vtkWindowToImageFilter
    from vtkmodules.util.numpy_support import vtk_to_numpy
    app = QtWidgets.QApplication([])
    w = QVTKRenderWindowInteractor()
    w.resize(64, 64); w.show(); app.processEvents()
    ren = vtkRenderer(); ren.SetBackground(1, 0, 0)
    w.GetRenderWindow().AddRenderer(ren); w.GetRenderWindow().Render()
    f = vtkWindowToImageFilter(); f.SetInput(w.GetRenderWindow()); f.ReadFrontBufferOff(); f.Update()
    px = vtk_to_numpy(f.GetOutput().GetPointData().GetScalars())
    ok = px.shape[0] > 0 and px[:, 0].mean() > 200 and px[:, 1].mean() < 50
    w.Finalize()
    print("GL_OK" if ok else "GL_BLACK")
""")

_gl_result: tuple[bool, str] | None = None


def probe_vtk_gl() -> tuple[bool, str]:
    """Render red in an embedded VTK widget in a subprocess; (ok, log)."""
    global _gl_result
    if _gl_result is None:
        try:
            r = subprocess.run([sys.executable, "-c", _PROBE % str(_REPO)], capture_output=True,
                               text=True, timeout=120, env=dict(os.environ))
            out = (r.stdout + r.stderr)[-2000:]
            _gl_result = ("GL_OK" in r.stdout, f"rc={r.returncode}: {out}")
        except subprocess.TimeoutExpired:
            _gl_result = (False, "GL probe timed out")
    return _gl_result


@pytest.fixture(scope="session")
def vtk_gl():
    """Require a VTK panel that renders (skip, or fail with REQUIRE_VTK_GL=1)."""
    ok, log = probe_vtk_gl()
    if not ok:
        msg = f"VTK cannot render in a Qt widget here ({log})"
        if os.environ.get("REQUIRE_VTK_GL") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    return True


def write_test_videos(folder, n_frames=60, size=(320, 180)):
    """One barcode test video per camera (B-frames, 29.97 fps, start time 1.5 s; Cam2 drops a
    camera frame before frame min(20, n_frames // 2)).

    Returns
    -------
    list of Path
        (4,) video files; frame n of each shows the number n.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for c in range(4):
        p = folder / f"Cam{c + 1}.mp4"
        if not p.exists():
            write_test_video(p, n_frames, size=size, start_time=1.5, gop=12,
                             drops=(min(20, n_frames // 2),) if c == 1 else ())
        out.append(p)
    return out


@pytest.fixture(scope="session")
def app_window(qapp, tmp_path_factory, vtk_gl):
    """One shared MainWindow over a 2-bird :func:`~pop3d.synth.builder.walking_sequence` with barcode test videos.

    Shared by every window test (one VTK render window per test leaks). Tests
    must not assume a starting frame; they seek first.
    """
    from app.main_window import MainWindow  # after configure_vtk(): VTK reads its settings when imported

    seq = walking_sequence(n_frames=60)
    seq.video_paths = write_test_videos(tmp_path_factory.mktemp("videos"), 60, seq.cameras[0].size)
    flags = Flags(np.array([5, 6, 30, 45]), np.array([0, 0, 1, 0]), np.array([1, 1, 0, -1]),
                  np.array(["fit_residual", "fit_residual", "gesd", "gesd"], object), np.ones(4))
    session = Session(seq, flags=flags)
    win = MainWindow(session)
    win.resize(1500, 900)
    win.show()
    yield win
    win.close()
    qapp.processEvents()


@pytest.fixture(scope="session")
def app_synth_root(tmp_path_factory):
    """A tiny synthetic dataset root with video (2 birds, 5 s, 320x180), made once per session."""
    root = tmp_path_factory.mktemp("app_synth")
    synthesize(root, birds=2, seconds=5, seed=2, resolution=(320, 180), progress=False)
    return root
