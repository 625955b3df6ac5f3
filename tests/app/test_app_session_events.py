"""The session's mutations are methods that emit their own event (what the app's widgets and tools use)."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from pop3d.synth.builder import walking_sequence

REPO = Path(__file__).resolve().parents[2]


def _session():
    from pop3d.state.session import Session

    s = Session(walking_sequence(n_frames=20))
    events = []
    s.data_changed.connect(lambda: events.append("data"))
    s.selection_changed.connect(lambda b: events.append(("bird", b)))
    return s, events


def test_set_lanes_emits_once_and_only_on_change():
    s, events = _session()
    ann = np.zeros_like(s.annotated)
    ann[3, 1] = True
    ver = np.zeros_like(s.verdicts)
    ver[7, 0] = True
    s.set_lanes(annotated=ann, verdicts=ver)
    assert events == ["data"] and s.annotated[3, 1] and s.verdicts[7, 0] and s.annotated.sum() == 1
    s.set_lanes(annotated=ann, verdicts=ver)  # the same: no redraw
    assert events == ["data"]
    ann[3, 1] = False
    assert s.annotated[3, 1]  # the session kept its own copy of the caller's array
    s.set_annotated_frame(3, [True, True])
    assert events == ["data", "data"] and s.annotated[3].all()
    s.set_annotated_frame(3, [True, True])
    assert events == ["data", "data"]


def test_point_changes_emit_and_reproject():
    s, events = _session()
    p3 = np.full(s.points3d[4, 0].shape, 7.0)
    p2 = np.full(s.points2d[:, 4, 0].shape, 1.0)
    s.set_bird_points(4, 0, p3, p2, emit=False)
    assert events == [] and (s.points3d[4, 0] == 7.0).all() and (s.points2d[:, 4, 0] == 1.0).all()
    s.notify_points_changed()
    assert events == ["data"]
    where = np.zeros(s.points3d.shape[:3], bool)
    where[10:15, 1] = np.isnan(s.points3d[10:15, 1]).any(-1)  # the fake head gap of bird 1
    assert where.any()
    filled = s.points3d.copy()
    filled[where] = [100.0, 200.0, 50.0]
    assert s.fill_points(where, filled) == int(where.sum())
    assert events == ["data", "data"] and np.allclose(s.points3d[where], [100.0, 200.0, 50.0])
    want = s.cameras[2].project(np.array([[100.0, 200.0, 50.0]]))[0]
    assert np.allclose(s.points2d[2][where], want)


def test_select_bird_is_the_one_selection():
    s, events = _session()
    s.select_bird(1)
    s.select_bird(1)
    assert events == [("bird", 1)] and s.selected_bird == 1


def test_the_app_imports_nothing_from_the_cli():
    code = textwrap.dedent(f"""
        import importlib, os, pkgutil, sys
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
        sys.path.insert(0, {str(REPO)!r})
        import app
        for m in pkgutil.iter_modules(app.__path__):
            importlib.import_module("app." + m.name)
        print(sorted(k for k in sys.modules if k == "pop3d.cli" or k.startswith("pop3d.cli.")))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_moved_helpers_are_still_reachable_from_the_cli():
    import pop3d.cli
    import pop3d.cli.cmd_sync
    from pop3d.sizes import size_type
    from pop3d.sync_markers import sync_columns

    assert pop3d.cli.size_type is size_type and size_type("960x540") == (960, 540)
    assert pop3d.cli.cmd_sync.sync_columns is sync_columns
    assert sync_columns(["sync:a", "b1:x", "sync_b"], "sync") == [0, 2]
