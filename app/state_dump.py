"""What a main window holds, as JSON: ``pop3d-app SEQ --dump-state F.json`` (and the tests) read it.

The dump is taken from the objects the window shows, not recomputed from disk,
so it proves what a user sees: the frame, the selected bird, the clicked frames
per bird, the verdicts, the flags, the live 3D points in the 3D panel, and the
fingerprints of the workspace files the window loaded.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from pop3d.atomic import write_text
from pop3d.jsonsafe import dumps


__all__ = ["window_state", "write_window_state"]


def window_state(win) -> dict:
    """The state of a :class:`~app.main_window.MainWindow` as a JSON-ready dict.

    Keys: ``frame`` (video frame), ``selected_bird`` (name or None), ``annotated_frames``
    (bird -> sorted video frames with at least one clicked keypoint), ``verdicts``
    (verdict -> count), ``flags`` (number of QA flags), ``live_points_3d`` (points in
    the 3D panel), ``fingerprints`` (path -> fingerprint dict of the files loaded),
    ``workspace`` (folder of the edits or None), ``scene`` (``vtk`` or ``placeholder``),
    ``scene_shown`` (the 3D panel has room and is shown), ``flag_strip`` (what the flag strip says),
    ``view_widths`` (px of each video view), ``predictions_drawn`` (detector points drawn in
    the video views at this frame).
    """
    s, tools = win.session, win.tools
    sel = s.selected_bird
    out = {"frame": int(s.playhead.frame), "selected_bird": None if sel is None else s.birds[sel],
           "annotated_frames": {b: [] for b in s.birds}, "verdicts": {}, "flags": int(len(s.flags.frame)),
           "live_points_3d": int(len(win.scene.live_points)),
           "scene": "vtk" if win.scene.paints_outside_qt else "placeholder",
           "workspace": None, "fingerprints": {}, "scene_shown": bool(win.scene.isVisible()),
           "flag_strip": win.flag_strip.text, "view_widths": [int(v.width()) for v in win.grid.views],
           "predictions_drawn": sum(len(v.overlay_points("predictions")) for v in win.grid.views)}
    fps = dict(s.workspace.reads) if s.workspace is not None else {}
    if tools is not None:
        frames, _, st = tools.doc.annotations.arrays()
        clicked = (st == 1).any(axis=(0, 3))  # (Fa, B): a clicked keypoint in some view
        for b, bird in enumerate(s.birds):
            out["annotated_frames"][bird] = [int(f) for f in frames[clicked[:, b]]]
        out["verdicts"] = dict(sorted(Counter(r[3] for r in tools.doc.verdicts.rows()).items()))
        out["workspace"] = str(tools.root)
        fps.update({str(fp.path): fp for fp in tools.doc.base_fps.values() if fp is not None})
    out["fingerprints"] = {str(p): fp.to_dict() for p, fp in sorted(fps.items())}
    return out


def write_window_state(win, path) -> Path:
    """Write :func:`window_state` as strict JSON (atomically); returns the path."""
    path = Path(path)
    write_text(path, dumps(window_state(win), indent=2) + "\n")
    return path
