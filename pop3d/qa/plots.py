"""QA report plots (PNG), drawn with matplotlib's Agg canvas (no pyplot, no GUI backend)."""

from __future__ import annotations

import io
import threading

import numpy as np

from pop3d.atomic import atomic_write

from .gaps import body_missing, gap_runs
from .posevar import PLANES, pose_variation

__all__ = ["write_plots", "import_matplotlib_in_background"]

_importing: list = []  # the background import's thread, while one was started and not joined


def _import_matplotlib() -> None:
    try:
        import matplotlib.backends.backend_agg  # noqa: F401
        import matplotlib.figure  # noqa: F401
    except Exception:  # noqa: BLE001 - the import in _figure raises it again, on the caller's thread
        pass


def import_matplotlib_in_background() -> None:
    """Start importing matplotlib's Figure and Agg canvas on a daemon thread (about 1 s of CPU,
    mostly on one core), so that the import overlaps the QA's reading and numpy passes (which
    release the GIL) instead of delaying the plots; :func:`write_plots` waits for it.

    Call it only where the calling thread imports nothing matplotlib imports until
    :func:`write_plots` (in ``pop3d qa``: pop3d's own modules), so the two threads never wait
    on each other's module locks. Does nothing once matplotlib is imported.
    """
    import sys

    if "matplotlib.figure" in sys.modules or _importing:
        return
    thread = threading.Thread(target=_import_matplotlib, name="pop3d-qa-import-matplotlib", daemon=True)
    _importing.append(thread)
    thread.start()


def _figure(w=8.0, h=4.0):
    while _importing:
        _importing.pop().join()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())


def _errors_plot(result, names, path):
    fig = _figure()
    ax = fig.add_subplot(111)
    e = result.errors
    for k, name in enumerate(names):
        x = e[..., k].ravel()
        x = x[np.isfinite(x)]
        if x.size:  # what ax.hist(bins=100, histtype="step") draws, binned by numpy: one artist each
            counts, edges = np.histogram(np.clip(x, 0, 1.0), bins=100)
            ax.stairs(counts, edges, label=name)
    ax.set_yscale("log")
    ax.set_xlabel("detector error / bird size (clipped at 1)")
    ax.set_ylabel("predictions")
    ax.legend(fontsize=7)
    _save(fig, path)


def _flags_plot(result, seq, path):
    fig = _figure(10, 4)
    ax = fig.add_subplot(111)
    lanes = dict(result.masks)
    lanes.update({f"GESD filter ({r})": m for r, m in getattr(result, "filter_masks", {}).items()})
    for i, m in enumerate(lanes.values()):
        f = np.flatnonzero(m.any(axis=(1, 2)))
        ax.scatter(f, np.full(f.size, i), s=2, marker="|")
    ax.set_yticks(range(len(lanes)), list(lanes))
    ax.set_xlabel("video frame")
    ax.set_xlim(0, max(seq.n_frames, 1))
    ax.set_title("flags over time (any bird / body part)")
    fig.tight_layout()
    _save(fig, path)


def _gaps_plot(seq, path):
    fig = _figure()
    ax = fig.add_subplot(111)
    _, _, length = gap_runs(body_missing(seq.points3d, seq.species))
    if length.size:
        ax.hist(length, bins=np.unique(np.r_[1, np.geomspace(1, max(length.max(), 2), 30).round()]))
        ax.set_xscale("log")
    ax.set_xlabel("gap length (video frames)")
    ax.set_ylabel("gaps")
    _save(fig, path)


def _posevar_plot(seq, path):
    names = set(seq.species.point_names)
    planes = {k: v for k, v in PLANES.items() if set(v) <= names}
    if not planes:
        return False
    res = pose_variation(seq.points3d, seq.species, planes)
    fig = _figure(10, 3.5 * len(res))
    for i, (name, pv) in enumerate(res.items()):
        for k, axis in enumerate("xyz"):
            ax = fig.add_subplot(len(res), 3, 3 * i + k + 1)
            ax.stairs(pv.histograms[k], pv.bin_edges_deg, fill=True)  # one artist, not a bar per bin
            ax.set_title(f"{name} normal vs {axis} ({pv.unique_orientations} unique)", fontsize=8)
            ax.set_xlabel("degrees", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    return True


def write_plots(seq, result, workspace) -> dict:
    """Write the QA PNGs; returns name -> path."""
    out = {}
    if result.errors is not None:
        p = workspace.path("QA", "qa_errors.png")
        _errors_plot(result, seq.species.keypoint_names, p)
        out["plot_errors"] = p
    p = workspace.path("QA", "qa_flags.png")
    _flags_plot(result, seq, p)
    out["plot_flags"] = p
    p = workspace.path("QA", "qa_gaps.png")
    _gaps_plot(seq, p)
    out["plot_gaps"] = p
    p = workspace.path("QA", "qa_pose_variation.png")
    if _posevar_plot(seq, p):
        out["plot_pose_variation"] = p
    return out
