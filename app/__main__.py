"""``pop3d-app``: open a sequence (or the demo) in the desktop app.

Usage::

    pop3d-app PATH                     # a sequence folder or a dataset root
    pop3d-app --demo                   # generate (once, cached) and open a synthetic session
    pop3d-app --demo --screenshot shot.png   # render everything, save the window, exit 0
    pop3d-app SEQ --screenshot shot.png --dump-state state.json   # and what the window holds, as JSON

System libraries are checked before Qt is imported, so a missing one gives
the Debian packages to install instead of a Qt abort.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

from pop3d.sizes import size_type

__all__ = ["main", "demo_path", "demo_ready", "demo_key", "build_window"]

_T0 = time.perf_counter()
DEMO_VERSION = "demo-v1"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pop3d-app", description=__doc__.split("\n\n")[0])
    p.add_argument("path", nargs="?", help="sequence folder or dataset root")
    p.add_argument("--demo", action="store_true",
                   help="open the synthetic demo session (generated once into the cache folder)")
    p.add_argument("--demo-dir", type=Path, default=None,
                   help="where the demo lives (default: $XDG_CACHE_HOME/pop3d/%s)" % DEMO_VERSION)
    p.add_argument("--workspace", type=Path, default=None, help="workspace folder (default: POP3DAP_Data)")
    p.add_argument("--frame", type=int, default=0, help="frame to show first")
    p.add_argument("--size", type=size_type, default=None,
                   help="window size WxH (default: as last time, else 1800x1000; --screenshot: 1800x1000)")
    p.add_argument("--screenshot", type=Path, default=None, metavar="FILE.png",
                   help="wait until every panel has rendered, save the whole window as PNG, exit")
    p.add_argument("--dump-state", type=Path, default=None, metavar="FILE.json",
                   help="wait like --screenshot, write what the window holds as JSON (frame, selected bird, "
                        "annotated frames, verdicts, flags, live 3D points, fingerprints of the files loaded), exit")
    p.add_argument("--timeout", type=float, default=120.0,
                   help="seconds --screenshot waits for the panels (default 120)")
    p.add_argument("--default-layout", action="store_true",
                   help="start with the default window layout (the saved one is neither read nor overwritten)")
    p.add_argument("--timing", action="store_true",
                   help="print start-up timings as JSON on stdout (s since start: demo ready, "
                        "first frame in all video views, all panels rendered)")
    return p


def demo_path(where: Path | None = None, log=print) -> Path:
    """The demo sequence folder, synthesised on first use (3 birds, 10 s, 960x540).

    Generation writes into a temporary folder next to the target and renames it,
    so an interrupted run never leaves a half-made demo behind.
    """
    if where is None:
        cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        where = cache / "pop3d" / DEMO_VERSION
    where = Path(where)
    if not demo_ready(where):
        from pop3d.synth import synthesize

        log(f"pop3d-app: generating the demo session in {where} (once)...")
        tmp = where.with_name(where.name + f".tmp{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        seq_dir = synthesize(tmp, birds=3, seconds=10, seed=1, resolution=(960, 540))
        _demo_qa(seq_dir, log)
        (tmp / "DONE").write_text(demo_key() + "\n")
        if where.exists():
            shutil.rmtree(where)
        tmp.rename(where)
    return _only_sequence(where)


def demo_key() -> str:
    """What the cached demo was made by: pop3d's version and a digest of the code that writes it.

    The synthesiser, the file formats and QA make the demo's files; a demo made by other
    code (an older install) is regenerated rather than opened as if it were current.
    """
    import hashlib

    import pop3d

    root = Path(pop3d.__file__).parent
    digest = hashlib.sha256()
    for sub in ("synth", "io", "qa"):
        for src in sorted((root / sub).glob("*.py")):
            digest.update(src.name.encode() + b"\0" + src.read_bytes())
    return f"pop3d {pop3d.__version__} code {digest.hexdigest()[:16]}"


def demo_ready(where: Path) -> bool:
    """Whether ``where`` holds a complete demo made by this code (its DONE file names :func:`demo_key`)."""
    try:
        return (Path(where) / "DONE").read_text().strip() == demo_key()
    except OSError:
        return False


def _demo_qa(seq_dir: Path, log) -> None:
    """Run the one QA step (detector and mo-cap checks) on the fresh demo so the timeline has flags."""
    from pop3d.errors import Pop3dError
    from pop3d.qa.step import step_qa

    try:
        step_qa(seq_dir, plots=False)
    except Pop3dError as exc:  # the demo still opens, without flags
        log(f"pop3d-app: QA on the demo failed, the timeline will show no flags: {exc}")


def _only_sequence(root: Path) -> Path:
    from pop3d.io.dataset import resolve_sequence_dir

    return resolve_sequence_dir(root)


def main(argv=None) -> int:
    """Entry point of ``pop3d-app``; returns the exit code."""
    args = _parser().parse_args(argv)
    if not args.demo and not args.path:
        _parser().error("give a PATH or --demo")
    if args.screenshot is not None or args.dump_state is not None:  # nobody to ask: a stale journal is set aside, never restored
        os.environ["POP3D_NONINTERACTIVE"] = "1"
    if args.default_layout:
        os.environ["POP3D_DEFAULT_LAYOUT"] = "1"
    from .gl_check import check_system, configure_vtk

    check = check_system()
    if not check.ok:
        print(check.message(), file=sys.stderr)
        return 3
    vtk_ok, vtk_reason = configure_vtk()
    try:
        from PySide6 import QtWidgets
    except ImportError as exc:
        print(f"pop3d-app: the GUI extra is not installed ({exc}): pip install 'pop3d[gui]'",
              file=sys.stderr)
        return 3
    from pop3d.errors import Pop3dError

    timings = {}
    try:
        path = demo_path(args.demo_dir, log=lambda m: print(m, file=sys.stderr)) if args.demo \
            else Path(args.path)
        timings["demo_ready_s"] = time.perf_counter() - _T0
        app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
        app.setApplicationName("pop3d")
        from pop3d.state.session import Session

        session = Session.open(path, workspace=args.workspace, predictions=False, background=True,
                               start_loading=False)  # the window starts it once the first frame is drawn
    except Pop3dError as exc:
        print(f"pop3d-app: {exc}", file=sys.stderr)
        return 2
    return _run(app, session, args, vtk_ok, vtk_reason, timings)


def build_window(session, size=(1800, 1000), frame: int = 0, vtk_ok: bool = True, vtk_reason: str = "",
                 settings=None):
    """The window exactly as ``pop3d-app`` builds it: deferred 3D panel, annotation tools (docks hidden),
    overlay legend (hidden, Ctrl+L), shown.

    The tests build it with this function, so they see what a user sees. ``size`` (W, H):
    None restores the size saved last time (else 1800x1000). The layout (docks,
    splitters, 3D panel) is restored from and saved on close to ``settings`` (default
    :func:`app.window_layout.app_settings`; none when ``POP3D_NONINTERACTIVE`` or
    ``POP3D_DEFAULT_LAYOUT`` (``--default-layout``) is set:
    ``--screenshot`` and ``--dump-state`` runs neither read nor write it).
    """
    from .main_window import MainWindow
    from .overlay_legend import install as install_legend
    from .window_layout import app_settings, restore_layout

    win = MainWindow(session, vtk=vtk_ok, vtk_reason=vtk_reason, defer_scene=True, tools=True)
    install_legend(win)  # before the layout is restored, so the saved layout includes the legend
    win.resize(*(size or (1800, 1000)))
    if settings is None and not (os.environ.get("POP3D_NONINTERACTIVE") or os.environ.get("POP3D_DEFAULT_LAYOUT")):
        settings = app_settings()
    if settings is not None:
        restore_layout(win, settings, geometry=size is None)
        win.layout_settings = settings
    session.playhead.frame = frame
    win.show()
    win.load_predictions_in_background()
    return win


def exits_early(args) -> bool:
    """True for ``--screenshot`` / ``--dump-state`` runs (render, save, exit)."""
    return args.screenshot is not None or args.dump_state is not None


def _run(app, session, args, vtk_ok, vtk_reason, timings) -> int:
    from PySide6 import QtCore

    size = args.size if args.size is not None or not exits_early(args) else (1800, 1000)
    win = build_window(session, size, args.frame, vtk_ok, vtk_reason)
    result = {"rc": 0}
    exits = args.screenshot is not None or args.dump_state is not None

    def on_settled(frame: int) -> None:
        if "all_panels_s" not in timings:
            on_view(0, frame)
            timings["all_panels_s"] = time.perf_counter() - _T0
            if args.timing:
                print(json.dumps({k: round(v, 3) for k, v in timings.items()}), flush=True)
        if exits and not result.get("saved") and not win.predictions_pending():  # the image shows them
            result["saved"] = True
            QtCore.QTimer.singleShot(0, lambda: finish(0))

    def finish(rc: int) -> None:
        if rc:
            print(f"pop3d-app: panels did not all render within {args.timeout:g} s "
                  f"(shown: {win.frames_shown()}); saving what is there", file=sys.stderr)
        if args.screenshot is not None:
            win.save_screenshot(args.screenshot)
            print(f"pop3d-app: wrote {args.screenshot}", file=sys.stderr)
        if args.dump_state is not None:
            from .state_dump import write_window_state

            write_window_state(win, args.dump_state)
            print(f"pop3d-app: wrote {args.dump_state}", file=sys.stderr)
        result["rc"] = rc
        win.close()
        app.quit()

    def on_view(_cam: int, frame: int) -> None:
        if "first_video_frame_s" not in timings and win.grid.all_shown(frame):
            timings["first_video_frame_s"] = time.perf_counter() - _T0

    win.grid.frame_shown.connect(on_view)
    QtCore.QTimer.singleShot(0, lambda: on_view(0, session.playhead.frame))  # frames already cached
    win.settled.connect(on_settled)
    if exits:
        timer = QtCore.QTimer(win)
        timer.setSingleShot(True)
        timer.timeout.connect(lambda: None if result.get("saved") else (result.update(saved=True), finish(1)))
        timer.start(int(args.timeout * 1000))
    QtCore.QTimer.singleShot(0, win._check_settled)
    rc = app.exec()
    return result["rc"] or rc


if __name__ == "__main__":
    sys.exit(main())
