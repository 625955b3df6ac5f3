"""Shared test configuration.

Shared fixtures are pytest plugins (``pytest_plugins``), not star imports:

* ``sequence_fixtures``: a real small Sequence and a Session over it (no Qt);
* ``video_fixtures``: small test videos like camera files (session-scoped);
* ``app_fixtures`` and ``app_tools_fixtures``: Qt/VTK, the shared app window and its
  annotation tools, when PySide6 is installed.

Helpers that are not fixtures (``click_view``, ``write_test_videos``, the calibration
renderers in ``board_views``...) are imported by name from these modules. ``tests/`` and the
repository root are on ``sys.path`` through ``pythonpath`` in pyproject.toml.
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

pytest_plugins = ["sequence_fixtures", "video_fixtures"]
if importlib.util.find_spec("PySide6") is not None:
    pytest_plugins += ["app_fixtures", "app_tools_fixtures"]
