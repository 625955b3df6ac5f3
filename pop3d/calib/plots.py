"""PNG plots for the calibration steps (matplotlib, Agg backend, no GUI)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from pop3d.atomic import write_bytes

__all__ = ["plot_intrinsics", "plot_sync", "plot_extrinsics"]


def _figure(rows: int, cols: int = 1, size=(9, 6)):
    import matplotlib  # deferred: +0.3 s, only with --plot

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=100, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False).ravel()


def _save(fig, path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return write_bytes(path, buf.getvalue())


def plot_intrinsics(result, detections, path: str | Path) -> Path:
    """Per-image reprojection RMS and board coverage of the image.

    Parameters
    ----------
    result : IntrinsicsResult
    detections : list of Detection (all found; used ones drawn in colour)
    path : PNG path
    """
    fig, (ax0, ax1) = _figure(1, 2, (12, 4.5))
    ax0.bar(np.arange(len(result.used)), result.per_image_rms, color="tab:blue")
    ax0.axhline(result.rms, color="k", lw=1, ls="--", label=f"overall {result.rms:.3f} px")
    ax0.set(xlabel="image (used)", ylabel="reprojection RMS (px)", title="Per-image error")
    ax0.legend()
    used = set(result.used)
    w, h = result.size
    for d in detections:
        style = dict(s=3, color="tab:green") if d.name in used else dict(s=3, color="0.7")
        ax1.scatter(d.corners_px[:, 0], d.corners_px[:, 1], **style)
    ax1.set(xlim=(-0.5, w - 0.5), ylim=(h - 0.5, -0.5), aspect="equal",
            title=f"Board coverage {100 * result.coverage:.0f}% of a 10x10 grid")
    return _save(fig, path)


def plot_sync(result, video_signal, video_onsets, mocap_count, mocap_frames, mocap_onsets,
              path: str | Path, threshold: float = 30.0) -> Path:
    """Video brightness, mo-cap marker count (with detected onsets) and fit residuals.

    Parameters
    ----------
    result : SyncResult
    video_signal : (F,) float, max pixel value per frame.
    video_onsets : (Kv,) float video frames.
    mocap_count : (T,) int seen sync markers per mo-cap frame.
    mocap_frames : (T,) int file frame numbers.
    mocap_onsets : (Km,) float mo-cap frames.
    """
    fig, (ax0, ax1, ax2) = _figure(3, 1, (11, 8))
    t = np.arange(len(video_signal)) / result.fps
    ax0.plot(t, video_signal, lw=0.7)
    ax0.vlines(np.asarray(video_onsets) / result.fps, 0, 255, color="tab:red", lw=0.6, label="onsets")
    ax0.set(ylabel="max pixel value", title=f"Video (rise > {threshold:g} = flash)")
    ax0.legend(loc="upper right")
    tm = (np.asarray(mocap_frames) - result.a) / result.b / result.fps
    ax1.step(tm, mocap_count, where="post", lw=0.7)
    ax1.vlines((np.asarray(mocap_onsets) - result.a) / result.b / result.fps, 0, np.max(mocap_count) + 1,
               color="tab:red", lw=0.6)
    ax1.set(ylabel="sync markers seen", title="Mo-cap (on the video clock, after sync)")
    ax2.plot(result.pairs[:, 0] / result.fps, result.residuals_ms, "o", ms=3)
    ax2.axhline(0, color="k", lw=0.8)
    ax2.set(xlabel="video time (s)", ylabel="residual (ms)",
            title=f"offset {result.offset_s:.4f} s, drift {result.drift_ppm:.1f} ppm, shift {result.shift}"
                  + (" (AMBIGUOUS)" if result.ambiguous else ""))
    for ax in (ax0, ax1):
        ax.set_xlim(t[0] if t.size else 0, t[-1] if t.size else 1)
    return _save(fig, path)


def plot_extrinsics(result, points_px, size, path: str | Path) -> Path:
    """Reprojection error per click and where the clicks lie in the image.

    Parameters
    ----------
    result : ExtrinsicsResult
    points_px : (N, 2) clicked pixels.
    size : (W, H)
    """
    fig, (ax0, ax1) = _figure(1, 2, (12, 4.5))
    err = result.errors_px
    ax0.bar(np.arange(err.size), err, color=np.where(result.inliers, "tab:blue", "tab:red"))
    ax0.set(xlabel="click", ylabel="reprojection error (px)", title=f"RMS {result.rms_px:.2f} px (red: outliers)")
    p = np.asarray(points_px)
    ax1.scatter(p[:, 0], p[:, 1], c=np.where(result.inliers, "tab:blue", "tab:red"), s=12)
    ax1.set(xlim=(-0.5, size[0] - 0.5), ylim=(size[1] - 0.5, -0.5), aspect="equal",
            title=f"Clicks cover {100 * result.image_coverage:.0f}% of the image (hull)")
    return _save(fig, path)
