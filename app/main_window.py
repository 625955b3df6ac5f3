"""MainWindow: the video grid, the 3D panel, the timeline and the transport bar of one session.

Layout: video grid (left) and 3D panel (right) over the timeline, the flag
strip (:class:`~app.flag_strip.FlagStrip`) and the transport bar at the bottom.
Every panel follows the session's Playhead; the window reports when all of them
show the current frame (:attr:`settled`), which the screenshot path and the
tests wait on.

The layout serves the video: the grid keeps the width the user gave it and the
tool docks (Annotate, Review) take their room from the 3D panel, which
collapses (hides) when less than :data:`SCENE_MIN_WIDTH` px would be left; only
then does the grid shrink. F4 shows or hides the 3D panel by hand. The layout
(docks, splitters, 3D panel shown, window geometry) is kept in ``QSettings``
(:mod:`app.window_layout`); a saved layout that does not restore is ignored.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from .flag_strip import FlagStrip
from .load_status import LoadStatus
from .window_layout import SCENE_MIN_WIDTH, PanelFit
from .frame_source import FrameSource
from .proxy_builder import ProxyBuilder, needs_proxy
from .scene_placeholder import ScenePlaceholder
from .timeline_view import TimelineView
from .transport_bar import TransportBar
from .video_grid import VideoGrid
from .video_view import OVERLAYS

__all__ = ["MainWindow", "SCENE_MIN_WIDTH"]

log = logging.getLogger(__name__)

_OVERLAY_KEYS = {"keypoints": "K", "skeleton": "S", "markers": "M", "boxes": "B", "predictions": "D"}


class MainWindow(QtWidgets.QMainWindow):
    """The app window over one :class:`~pop3d.state.session.Session`.

    Parameters
    ----------
    session : Session
    sources : list of FrameSource or None, optional
        One per camera; by default opened from the sequence's video paths.
    vtk : bool
        Show the VTK 3D panel (False: a note explaining why not).
    vtk_reason : str
        Shown instead of the panel when ``vtk`` is False.
    defer_scene : bool
        Build the 3D panel (and import VTK) only after the video views show their first
        frame, so they appear sooner (``pop3d-app`` does this); ``is_settled`` waits for it.
    tools : bool
        Add the annotation, review, job, export and wizard tools (:meth:`add_tools`),
        with their docks hidden until asked for (``pop3d-app`` does this).

    Attributes
    ----------
    scene : ScenePanel or ScenePlaceholder
        The 3D panel; a placeholder (same methods, draws nothing) while it loads or without VTK.
    tools : app.annotation_tools.AnnotationTools or None

    Signals
    -------
    settled(int)
        Every panel shows this frame (the current one).
    scene_ready(object)
        The final 3D panel is in place (emitted once, after a deferred build; never
        when ``vtk`` is False: the placeholder stays).
    """

    settled = QtCore.Signal(int)
    scene_ready = QtCore.Signal(object)
    _predictions_read = QtCore.Signal(object, object)  # array or None, problems (from a thread)

    def __init__(self, session, sources=None, vtk: bool = True, vtk_reason: str = "",
                 defer_scene: bool = False, tools: bool = False, parent=None) -> None:
        super().__init__(parent)
        self.session = session
        self.setWindowTitle(f"pop3d - {session.sequence.name}")
        self.sources = self._open_sources(session) if sources is None else list(sources)
        self.grid = VideoGrid(session, self.sources, self)
        self._scene_pending = bool(vtk and defer_scene)
        self.scene = self._placeholder("3D panel: loading...") if self._scene_pending \
            else self._make_scene(vtk, vtk_reason)
        self.timeline = TimelineView(session, self)
        self.transport = TransportBar(session, self)
        self.flag_strip = FlagStrip(session, self.transport.flags, self)
        self.flag_strip.requested.connect(self._on_strip_request)
        self._layout_panels()
        self._build_menus()
        self._status = QtWidgets.QLabel(self)
        self.statusBar().addPermanentWidget(self._status)
        self.load_status = LoadStatus.attach(self) if session.loader is not None else None
        session.playhead.frame_changed.connect(self._on_frame_changed)
        session.selection_changed.connect(self._on_selection_changed)
        self.grid.frame_shown.connect(self._check_settled)
        if self._scene_pending:
            self.grid.frame_shown.connect(self._maybe_build_scene)
            QtCore.QTimer.singleShot(0, self._maybe_build_scene)  # cached frames were shown already
        self.transport.playing_changed.connect(
            lambda on: [v.set_paused(not on) for v in self.grid.views])
        self.transport.playing_changed.connect(  # 3D panel at 2 renders/s while playing (bench_app: 10 -> 27 fps/view)
            lambda on: setattr(self.scene, "min_interval_ms", 500.0 if on else 100.0))
        self.scene.rendered.connect(self._check_settled)
        self._on_frame_changed(session.playhead.frame)
        self.proxies = None
        self._start_proxies()
        self._predictions_read.connect(self._on_predictions_read, QtCore.Qt.ConnectionType.QueuedConnection)
        self._predictions_pending = False
        self.tools = None
        self.layout_settings = None  # the QSettings the layout is saved to on close (restore_layout)
        if tools:
            self.add_tools(show=False)  # docks hidden until asked for (F2 / F3)

    def add_tools(self, workspace=None, show: bool | None = None):
        """Add (once) the annotation, review, job, export and wizard tools; returns them (also ``tools``).

        Calling it again returns the same tools, moved to ``workspace`` when one is given.
        ``show`` shows or hides the Annotate/Review docks, and with them annotation mode
        (default: shown on the first call, unchanged afterwards); F2 and F3 toggle them.
        """
        from .annotation_tools import AnnotationTools

        if self.tools is None:
            self.tools = AnnotationTools(self.session, self, workspace)
            show = True if show is None else show
            bar = self.menuBar()  # keep Help the last menu
            bar.removeAction(self._help_menu.menuAction())
            bar.addMenu(self._help_menu)
            for dock in (self.tools.annotation_dock, self.tools.review_dock):
                dock.visibilityChanged.connect(self.panels.fit_soon)
            self.flag_strip.set_verdict_source(self.tools.flag_review.verdict_of)
        elif workspace is not None:
            self.tools.set_workspace(workspace)
        if show is not None:
            self.tools.show_docks(show)
        return self.tools

    def load_predictions_in_background(self) -> threading.Thread:
        """Read the session's detector predictions off the GUI thread, then show them
        (:meth:`predictions_pending` until they are laid in; ``settled`` is emitted again then)."""
        self._predictions_pending = True

        def work():
            problems: list[str] = []
            self._predictions_read.emit(self.session.read_predictions(problems), problems)

        thread = threading.Thread(target=work, name="read-predictions", daemon=True)
        thread.start()
        return thread

    def tables_loading(self) -> bool:
        """True while the background load still has tables to lay in."""
        return self.load_status is not None and self.load_status.loading()

    def predictions_pending(self) -> bool:
        """True while :meth:`load_predictions_in_background` has not laid its predictions in."""
        return self._predictions_pending

    def _on_predictions_read(self, predictions, problems) -> None:
        if getattr(self, "_shut", False):
            return
        self._predictions_pending = False
        self.session.problems.extend(problems)
        if predictions is not None:
            self.session.set_predictions(predictions)
            self.statusBar().showMessage("detector predictions loaded", 5000)
        QtCore.QTimer.singleShot(0, self._check_settled)  # a screenshot waiting for them goes on

    # ------------------------------------------------------------ public
    def is_settled(self) -> bool:
        """True when views, 3D panel and timeline all show the current frame (and the tables have landed)."""
        f = self.session.playhead.frame
        if self._scene_pending or self.tables_loading():
            return False
        scene_ok = self.scene.shows_frame(f) or not self.scene.isVisible()  # a hidden 3D panel waits for nothing
        return self.grid.all_shown(f) and scene_ok and self.timeline.drawn_frame == f

    def frames_shown(self) -> dict[str, int]:
        """Frame each panel shows, by panel name."""
        out = {v.cam.name or f"view{v.camera}": v.shown_frame for v in self.grid.views}
        if self.scene.paints_outside_qt:
            out["3d"] = self.scene.rendered_frame
        out["timeline"] = self.timeline.drawn_frame
        out["spinbox"], out["slider"] = self.transport.shown_frames()
        return out

    def grab_composite(self) -> QtGui.QImage:
        """The whole window as an image, with the VTK panel pasted in.

        ``QWidget.grab`` cannot capture the VTK panel (it paints outside Qt);
        its pixels are read with vtkWindowToImageFilter and drawn over the grab.
        """
        img = self.grab().toImage().convertToFormat(QtGui.QImage.Format.Format_RGB888)
        if self.scene.paints_outside_qt and self.scene.isVisible():
            self.scene.render_now()
            arr = np.ascontiguousarray(self.scene.grab_image())
            h, w = arr.shape[:2]
            panel = QtGui.QImage(arr.data, w, h, 3 * w, QtGui.QImage.Format.Format_RGB888).copy()
            dpr = img.devicePixelRatio() or 1.0
            top_left = self.scene.mapTo(self, QtCore.QPoint(0, 0))
            target = QtCore.QRectF(top_left.x() * dpr, top_left.y() * dpr,
                                   self.scene.width() * dpr, self.scene.height() * dpr)
            painter = QtGui.QPainter(img)
            painter.drawImage(target, panel)
            painter.end()
        return img

    def save_screenshot(self, path) -> Path:
        """Write :meth:`grab_composite` to a PNG (atomically)."""
        from pop3d.atomic import atomic_write

        path = Path(path)
        buf = QtCore.QBuffer()
        buf.open(QtCore.QIODevice.OpenModeFlag.WriteOnly)
        if not self.grab_composite().save(buf, "PNG"):
            raise OSError(f"{path}: could not encode the screenshot as PNG")
        with atomic_write(path, "wb") as fh:
            fh.write(bytes(buf.data()))
        return path

    def help_rows(self) -> list[tuple[str, str, str]]:
        """(menu, keys, what it does) of every shortcut, each action once, in menu order."""
        seen, rows = set(), []
        for menu, keys, text, act in _menu_shortcuts(self.menuBar()):
            if id(act) not in seen:
                seen.add(id(act))
                rows.append((menu, keys, text))
        return rows

    def show_help(self) -> None:
        """A dialog listing every keyboard shortcut once, by menu; it scrolls and fits the window."""
        from .help_dialog import HelpDialog

        self._help_box = HelpDialog(self.help_rows(), self)
        self._help_box.open()

    def fit_panels(self) -> None:
        """Split the top row again (grid first, 3D panel gets the rest or is hidden)."""
        self.panels.fit()

    def set_scene_wanted(self, on: bool) -> None:
        """Show (when there is room) or hide the 3D panel (F4)."""
        self.panels.set_scene_wanted(on)

    def closeEvent(self, event):  # noqa: N802 (Qt override)
        self.shutdown()
        super().closeEvent(event)

    def shutdown(self) -> None:
        """Stop playback, disconnect panels, close decoders and the VTK window."""
        if getattr(self, "_shut", False):
            return
        self._shut = True
        if self.load_status is not None:  # the loader's thread finishes the tables being read, then stops
            self.load_status.stop()
        if self.layout_settings is not None:
            from .window_layout import save_layout

            save_layout(self, self.layout_settings)
        self.flag_strip.detach()
        if self.tools is not None:
            self.tools.shutdown()
        self.transport.detach()
        self.grid.detach()
        self.session.playhead.frame_changed.disconnect(self._on_frame_changed)
        self.session.selection_changed.disconnect(self._on_selection_changed)
        if self.proxies is not None:
            self.proxies.cancel()
        self.scene.finalize()
        for s in self.sources:
            if s is not None:
                s.close()

    # ---------------------------------------------------------- building
    def _open_sources(self, session) -> list:
        out = []
        for c, path in enumerate(session.sequence.video_paths or [None] * session.n_cameras):
            if path is None or not Path(path).exists():
                out.append(None)
                continue
            try:
                out.append(FrameSource(self._playback_file(session, path), camera=c, original=path,
                                       parent=self))
            except Exception as exc:  # an unreadable video must not stop the app: say so
                log.warning("camera %d: cannot open %s: %s", c + 1, path, exc)
                out.append(None)
        return out

    def _playback_file(self, session, path) -> Path:
        """The proxy of ``path`` when one exists in the workspace, else ``path``."""
        root = session.workspace_root
        if root is not None:
            try:
                from pop3d.video.proxy import find_proxy

                proxy = find_proxy(root / "proxies", path)
                if proxy is not None:
                    return proxy
            except (ImportError, OSError):
                pass
        return Path(path)

    def _start_proxies(self) -> None:
        """Make missing proxies of large videos in the background; switch to each when done."""
        root = self.session.workspace_root
        todo = [(c, s.original or s.path) for c, s in enumerate(self.sources)
                if s is not None and s.path == (s.original or s.path) and needs_proxy(s.size)]
        if root is None or not todo:
            return
        self.proxies = ProxyBuilder(todo, root / "proxies", parent=self)
        self.proxies.progress.connect(
            lambda d, t: self.statusBar().showMessage(f"making playback proxies: {100 * d // max(t, 1)}%"))
        self.proxies.failed.connect(lambda m: self.statusBar().showMessage(f"proxies failed: {m}", 20000))
        self.proxies.finished.connect(self._use_proxies)
        self.proxies.start()

    def _use_proxies(self, proxies: dict) -> None:
        for cam, path in proxies.items():
            old = self.sources[cam]
            self.sources[cam] = FrameSource(path, camera=cam, original=old.original or old.path, parent=self)
            self.grid.views[cam].set_source(self.sources[cam])
            old.close()
        self.statusBar().showMessage("playback proxies ready", 5000)

    def _make_scene(self, vtk: bool, reason: str):
        if vtk:
            from .scene_panel import ScenePanel

            return ScenePanel(self.session, parent=self)
        return self._placeholder(f"3D panel unavailable:\n{reason}")

    def _placeholder(self, text: str) -> ScenePlaceholder:
        return ScenePlaceholder(text, self)

    def _maybe_build_scene(self, *_) -> None:
        """Deferred 3D panel: build it once every view shows its first frame."""
        if not self._scene_pending or getattr(self, "_scene_scheduled", False) \
                or not self.grid.all_shown(self.session.playhead.frame):
            return
        self._scene_scheduled = True
        self.grid.frame_shown.disconnect(self._maybe_build_scene)
        QtCore.QTimer.singleShot(0, self._build_scene)  # after the views have painted

    def _build_scene(self) -> None:
        if getattr(self, "_shut", False):
            return
        placeholder, self.scene = self.scene, self._make_scene(True, "")
        self._top.replaceWidget(self._top.indexOf(placeholder), self.scene)
        placeholder.deleteLater()
        self._scene_pending = False
        self.scene.rendered.connect(self._check_settled)
        self.scene.setVisible(placeholder.isVisible())
        self.panels.scene_replaced()
        self.scene_ready.emit(self.scene)

    def _layout_panels(self) -> None:
        top = self._top = QtWidgets.QSplitter(QtCore.Qt.Orientation.Horizontal, self)
        top.addWidget(self.grid)
        top.addWidget(self.scene)
        top.setStretchFactor(0, 3)
        top.setStretchFactor(1, 2)
        top.setCollapsible(0, False)
        top.setSizes([1100, 700])
        self.panels = PanelFit(self, top)
        main = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical, self)
        main.addWidget(top)
        main.addWidget(self.timeline)
        main.setStretchFactor(0, 4)
        main.setStretchFactor(1, 1)
        main.setSizes([700, 230])
        central = QtWidgets.QWidget(self)
        lay = QtWidgets.QVBoxLayout(central)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(main, 1)
        lay.addWidget(self.flag_strip)
        lay.addWidget(self.transport)
        self.setCentralWidget(central)

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file_menu = bar.addMenu("&File")
        self._add(file_menu, "Save &screenshot...", "Ctrl+Shift+S", self._ask_screenshot)
        self._add(file_menu, "&Quit", "Ctrl+Q", self.close)
        play = bar.addMenu("&Playback")
        for act in self.transport.actions.values():
            play.addAction(act)
            self.addAction(act)
        view = bar.addMenu("&View")
        self._view_actions = []
        for name in OVERLAYS:
            a = self._add(view, f"Show {name}", _OVERLAY_KEYS[name],
                          lambda on, n=name: self.grid.set_overlay(n, on), checkable=True)
            a.setChecked(True)
            self._view_actions.append(a)
        view.addSeparator()
        self.scene_action = self._add(view, "Show the 3D panel", "F4", self.panels.set_scene_wanted, checkable=True)
        self.scene_action.setChecked(True)
        follow = self._add(view, "&Follow selected bird", "Z", self.grid.set_follow, checkable=True)
        nxt = self._add(view, "Select next bird", "Tab", self._select_next_bird)
        expand = self._add(view, "&Expand timeline lanes by reason", "E", self.timeline.set_expanded,
                           checkable=True)
        whole = self._add(view, "Show whole timeline", "Ctrl+0",
                          lambda: self.timeline.show_range(0, self.session.n_frames - 1))
        self._view_actions += [follow, nxt, expand, whole]
        help_menu = self._help_menu = bar.addMenu("&Help")
        self._view_actions.append(self._add(help_menu, "&Keyboard shortcuts", "F1", self.show_help))

    def _add(self, menu, text, key, handler, checkable=False) -> QtGui.QAction:
        act = QtGui.QAction(text, self)
        act.setShortcut(QtGui.QKeySequence(key))
        act.setShortcutContext(QtCore.Qt.ShortcutContext.WindowShortcut)
        act.setCheckable(checkable)
        if checkable:
            act.toggled.connect(lambda on: handler(on))
        else:
            act.triggered.connect(lambda _=False: handler())
        menu.addAction(act)
        self.addAction(act)
        return act

    # ---------------------------------------------------------- handlers
    def _ask_screenshot(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save screenshot", "pop3d.png", "PNG (*.png)")
        if path:
            self.save_screenshot(path)

    def _select_next_bird(self) -> None:
        n = len(self.session.birds)
        cur = self.session.selected_bird
        self.session.select_bird(0 if cur is None else (cur + 1) % n)

    def _on_strip_request(self, action: str) -> None:
        """A flag strip button: move between flags here, verdicts in the annotation tools."""
        if action in ("previous", "next"):
            self.transport.jump_flag(-1 if action == "previous" else 1)
        elif self.tools is not None:
            self.tools.flag_review.act(action)
        else:
            self.statusBar().showMessage("verdicts need the annotation tools (F3)", 5000)

    def _on_frame_changed(self, frame: int) -> None:
        s = self.session
        bird = "none selected (Tab)" if s.selected_bird is None else s.birds[s.selected_bird]
        self._status.setText(f"frame {frame} / {s.n_frames - 1}   t = {frame / s.fps:.3f} s   bird {bird}")
        QtCore.QTimer.singleShot(0, self._check_settled)

    def _on_selection_changed(self, _bird) -> None:
        self._on_frame_changed(self.session.playhead.frame)

    def _check_settled(self, *_) -> None:
        if self.is_settled():
            self.settled.emit(self.session.playhead.frame)


def _menu_shortcuts(widget, title: str = "") -> list[tuple]:
    """(menu title, keys, text, action) of every action with a shortcut in a menu bar or menu, depth first."""
    rows = []
    for act in widget.actions():
        if act.menu() is not None:
            rows += _menu_shortcuts(act.menu(), title or act.text().replace("&", ""))
        elif act.shortcuts():
            keys = ", ".join(k.toString() for k in act.shortcuts())
            rows.append((title, keys, act.text().replace("&", ""), act))
    return rows
