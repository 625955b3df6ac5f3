"""Qt/VTK fixtures and small synthetic scenes for the app and state tests.

``tests/conftest.py`` can do ``from app_fixtures import *``; the app test
modules import it themselves too.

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
from types import SimpleNamespace

import numpy as np
import pytest

_REPO = Path(__file__).resolve().parents[1]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

from app.gl_check import configure_vtk  # noqa: E402  (no Qt import)

configure_vtk()

__all__ = ["vtk_gl", "make_camera", "make_fake_sequence", "fake_sequence", "fake_session",
           "write_test_videos", "app_window", "app_synth_root",
           "probe_vtk_gl"]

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


def make_camera(center, target, size=(320, 180), f=260.0, name="Cam"):
    """A pop3d Camera at ``center`` (mm) looking at ``target`` (mm), z up."""
    import cv2

    from pop3d.camera import Camera

    c = np.asarray(center, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    rvec = cv2.Rodrigues(R)[0].ravel()
    K = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1.0]])
    return Camera(K, np.zeros(5), rvec, -R @ c, size, name)


def make_fake_sequence(n_frames=60, n_birds=2, size=(320, 180), seed=0):
    """A duck-typed Sequence: 4 cameras on the arena corners, birds walking in circles.

    points3d (F, B, P, 3) world mm; points2d (C, F, B, P, 2) px from Camera.project;
    bbox (C, F, B, 4). Bird 1's head is missing on frames 10-14 (a mo-cap gap).
    """
    from pop3d.species import default_species

    sp = default_species()
    rng = np.random.default_rng(seed)
    cams = [make_camera(c, (0, 0, 150), size=size, name=f"Cam{i + 1}")
            for i, c in enumerate([(-1800, -2100, 1600), (1800, -2100, 1600),
                                   (1800, 2100, 1600), (-1800, 2100, 1600)])]
    p = sp.n_points
    layout = rng.normal(0, 25, (p, 3))
    layout[sp.point_body == 1] += [60, 0, 80]  # head ahead of and above the body
    layout[:, 2] += 150
    t = np.arange(n_frames) / 30.0
    pts = np.empty((n_frames, n_birds, p, 3))
    for b in range(n_birds):
        ang = t * 0.8 + b * np.pi / max(n_birds, 1)
        r = 600 + 300 * b
        centre = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(ang)], -1)
        heading = ang + np.pi / 2
        c, s = np.cos(heading), np.sin(heading)
        rot = np.zeros((n_frames, 3, 3))
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1
        pts[:, b] = np.einsum("fij,pj->fpi", rot, layout) + centre[:, None]
    if n_birds > 1:
        pts[10:15, 1][:, sp.point_body == 1] = np.nan
    p2 = np.stack([cam.project(pts) for cam in cams])
    lo, hi = np.nanmin(p2, axis=3), np.nanmax(p2, axis=3)
    bbox = np.concatenate([lo - 20, hi - lo + 40], axis=-1)
    return SimpleNamespace(name="FakeSeq", path=Path("/nonexistent/FakeSeq"), species=sp,
                           birds=[f"{100 + b}_0107" for b in range(n_birds)], cameras=cams,
                           point_names=sp.point_names, points3d=pts, points2d=p2,
                           points2d_filtered=None, bbox=bbox, sync=None, n_frames=n_frames,
                           frame_counts=[n_frames] * 4, video_paths=[None] * 4,
                           metadata={}, problems=[])


@pytest.fixture
def fake_sequence():
    """A 60-frame, 2-bird duck-typed sequence without video."""
    return make_fake_sequence()


@pytest.fixture
def fake_session(fake_sequence):
    """A Session over :func:`fake_sequence` with a few flags."""
    from pop3d.state.session import Flags, Session

    frames = np.array([5, 6, 30, 31, 45])
    flags = Flags(frames, np.array([0, 0, 1, 1, 0]), np.array([1, 1, 0, 0, -1]),
                  np.array(["fit_residual", "fit_residual", "gesd", "gesd", "gesd"], object),
                  np.linspace(1, 2, 5))
    return Session(fake_sequence, flags=flags)


def write_test_videos(folder, n_frames=60, size=(320, 180)):
    """One barcode test video per camera (B-frames, 29.97 fps, start time 1.5 s; Cam2 drops a
    camera frame before frame min(20, n_frames // 2)).

    Returns
    -------
    list of Path
        (4,) video files; frame n of each shows the number n.
    """
    from pop3d.video.testvideo import write_test_video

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
    """One shared MainWindow over a fake 2-bird sequence with barcode test videos.

    Shared by every window test (one VTK render window per test leaks). Tests
    must not assume a starting frame; they seek first.
    """
    from app.main_window import MainWindow
    from pop3d.state.session import Flags, Session

    seq = make_fake_sequence(n_frames=60)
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
    from pop3d.synth import synthesize

    root = tmp_path_factory.mktemp("app_synth")
    synthesize(root, birds=2, seconds=5, seed=2, resolution=(320, 180), progress=False)
    return root
