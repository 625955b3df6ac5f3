"""Figures of the app's start-up imports (printed, never asserted): what each lazily imported module would add.

The app imports a few modules where they are used rather than at the top of a module,
because showing the window does not need them and they cost. This prints, for each of
them, the extra import time on top of the modules the window is built from (each in a
fresh interpreter, the minimum of ``--runs`` runs), and the import time of those
window modules themselves. A module worth less than a few ms belongs at the top.

Run::

    .venv/bin/python benchmarks/bench_app_imports.py [--runs 5] [MODULE ...]

(no display needed: Qt's offscreen platform). The machine's load changes the figures:
give ``uptime`` with them.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: what building the window imports (app.__main__.build_window's modules, the annotation tools included)
WINDOW = ("PySide6.QtWidgets", "pyqtgraph", "app.main_window", "app.annotation_tools", "app.video_grid",
          "app.timeline_view", "pop3d.state.session")
#: the modules imported lazily in app/ (where, and why: the comment at each import)
LAZY = ("app.scene_panel",  # the deferred 3D panel (VTK): app.main_window
        "app.export_dialog", "app.recording_wizard",  # dialogs opened from the Tools menu: app.annotation_tools
        "pop3d.pipeline.steps", "pop3d.qa.step", "pop3d.qa.gaps",  # background jobs: app.background_jobs
        "pop3d.video.worker",  # the decoder thread, once a view has a video: app.frame_source
        "pop3d.assemble")  # the wizard's assemble page


def _extra_ms(module: str, base: tuple[str, ...]) -> float:
    """Milliseconds to import ``module`` in a fresh interpreter that has imported ``base``."""
    code = (f"import {', '.join(base)}\n" if base else "") + (
        "import time; t = time.perf_counter()\n"
        f"import {module}\n"
        "print((time.perf_counter() - t) * 1e3)")
    env = dict(os.environ, PYTHONPATH=str(REPO), QT_QPA_PLATFORM="offscreen")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.split()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("modules", nargs="*", default=list(LAZY), help="modules to time (default: the lazy ones)")
    p.add_argument("--runs", type=int, default=3, help="runs per module, the minimum is printed (default 3)")
    args = p.parse_args(argv)
    win = min(_extra_ms(", ".join(WINDOW), ()) for _ in range(args.runs))
    print(f"window modules ({', '.join(WINDOW)}): {win:.0f} ms")
    for m in args.modules:
        ms = min(_extra_ms(m, WINDOW) for _ in range(args.runs))
        print(f"  + {m}: {ms:.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
