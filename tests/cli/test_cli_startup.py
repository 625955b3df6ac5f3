"""`pop3d --help` builds the whole parser without the heavy libraries (measured: pandas +0.45 s,
scipy.stats +1.3 s, cv2 +0.1 s, av +0.1 s; the commands import them when they run)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HEAVY = ["pandas", "scipy", "cv2", "av", "matplotlib", "dask", "distributed", "h5py", "ezc3d", "psygnal",
         "tqdm", "yaml"]


def _imported_after(code: str) -> list[str]:
    probe = f"import json, sys\n{code}\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, check=True,
                         env=dict(os.environ, PYTHONPATH=str(REPO)))
    return json.loads(out.stdout.splitlines()[-1])


def test_help_imports_no_heavy_library():
    loaded = _imported_after("import pop3d.cli\npop3d.cli.build_parser()")
    assert "pop3d" in loaded
    assert sorted(set(HEAVY) & set(loaded)) == []


def test_a_command_still_finds_what_it_defers():
    loaded = _imported_after("from pop3d.cli import cmd_info\nfrom pop3d.io.dataset import read_sequence")
    assert "pandas" in loaded  # the probe sees a deferred import once it runs


def test_lazy_package_names_resolve():
    import pop3d.io
    import pop3d.review
    import pop3d.video

    assert pop3d.io.read_sequence.__module__ == "pop3d.io.dataset"
    assert pop3d.review.EditDocument.__module__ == "pop3d.review.document"
    assert pop3d.video.probe_video.__module__ == "pop3d.video.probe"
    for pkg in (pop3d.io, pop3d.review, pop3d.video):
        assert all(getattr(pkg, name) is not None for name in pkg.__all__)
