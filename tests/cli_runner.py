"""Running the ``pop3d`` command from tests: in this process, or as the real command in a child."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
from pathlib import Path

from pop3d.cli import main

REPO = Path(__file__).resolve().parents[1]


def run_in_process(*args) -> tuple[int, str, str]:
    """``pop3d ARGS`` through :func:`pop3d.cli.main` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def run_command(*args) -> subprocess.CompletedProcess:
    """``python -m pop3d ARGS`` in a child process from the repository (text stdout and stderr captured)."""
    return subprocess.run([sys.executable, "-m", "pop3d", *map(str, args)], capture_output=True, text=True,
                          cwd=REPO)
