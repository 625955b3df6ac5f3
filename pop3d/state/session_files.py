"""Workspace and side files a session shows: propagated results and detector predictions."""

from __future__ import annotations

from pathlib import Path

from ..errors import Pop3dError
from ..workspace import Workspace

__all__ = ["read_workspace_points", "read_propagation_or_none", "read_predictions_or_none"]


def read_workspace_points(seq, workspace_root=None, problems: list | None = None) -> tuple:
    """pop3d's propagated results of a sequence, laid onto its frames and birds.

    Parameters
    ----------
    seq : Sequence
    workspace_root : str or Path, optional
        Default ``<sequence>/POP3DAP_Data``.

    Returns
    -------
    (points3d (F, B, P, 3) world mm, points2d (C, F, B, P, 2) px, bbox (C, F, B, 4) px),
    or (None, None, None) when the workspace holds no usable ``T.propagation.npz``.
    """
    return read_propagation_or_none(Workspace(seq.path, workspace_root), seq, problems if problems is not None else [])


def read_propagation_or_none(ws: Workspace, seq, problems: list, checks: list | None = None) -> tuple:
    """(points3d, points2d, bbox) through the workspace's one reader; a file that does not fit is a problem.

    ``checks``: map the arrays lazily, their CRC check appended here
    (:func:`pop3d.workspace.results.read_propagation`)."""
    try:
        return ws.read_propagation(seq, checks)
    except Pop3dError as exc:
        problems.append(f"{exc}; showing the published points")
        return None, None, None


def read_predictions_or_none(folder: Path, seq, problems: list):
    """(C, F, B, K, 2) px detector predictions from ``Predictions/``, or None."""
    if not folder.is_dir():
        return None
    from ..qa.predictions import load_predictions

    cams = [c.name for c in seq.cameras]
    try:
        pred = load_predictions(folder, cams, list(seq.birds), list(seq.species.keypoint_names),
                                seq.points3d.shape[0])
    except Pop3dError as exc:
        problems.append(f"predictions not shown: {exc}")
        return None
    problems.extend(pred.problems)
    return pred.points_px
