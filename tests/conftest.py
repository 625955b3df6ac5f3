"""Shared test configuration.

* GUI fixtures (Qt, VTK GL probe, app window) come from ``app_fixtures`` when
  PySide6 is installed.
* Synthetic sessions are generated once per test session (``--no-video`` at 4K
  for accuracy tests; a short low-resolution session with video for GUI/video).
"""

from __future__ import annotations

import importlib.util
import os

import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")
# The app's per-user settings (QSettings) go to a private folder, and windows start with the
# default layout (as ``pop3d-app --default-layout``), so that no test reads a layout saved by a
# user or by an earlier test; the layout tests pass their own settings to ``build_window``.
os.environ["XDG_CONFIG_HOME"] = tempfile.mkdtemp(prefix="pop3d-test-config-")
os.environ["POP3D_DEFAULT_LAYOUT"] = "1"

if importlib.util.find_spec("PySide6") is not None:
    from app_fixtures import *  # noqa: F401,F403

from video_fixtures import camera_video, open_gop_video, reference_frames, video_dir  # noqa: E402,F401
