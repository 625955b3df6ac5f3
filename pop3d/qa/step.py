"""The one QA step: what ``pop3d qa``, the app's QA job and the demo all run.

:func:`qa_steps` reads the sequence, picks the points export uses (pop3d's
propagation in the workspace when ``pop3d run`` wrote it, else the published
``Annotation/`` files; ``points=``), the detector predictions (``predictions="auto"``:
``<sequence>/Predictions/`` when present), the mo-cap quality (rigid-fit residuals and
marker distances from ``POP3DAP_Data/Data``), runs every flag
(:func:`pop3d.qa.report.run_qa`) and writes the results into the workspace
(:func:`write_qa_outputs`: flags, filtered 2D and report committed together with
:func:`pop3d.atomic.commit_set` under the workspace lock; a reader never sees the
flags of one run with the report of another). The report's provenance lists every
file read. It is a generator yielding ``(fraction, message)`` progress;
:func:`step_qa` runs it to the end.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..errors import Pop3dError

__all__ = ["QaOutcome", "qa_steps", "step_qa", "choose_points", "write_qa_outputs", "POINT_CHOICES"]

#: the ``points`` choices: auto (workspace when present), workspace, published
POINT_CHOICES = ("auto", "workspace", "published")


@dataclasses.dataclass
class QaOutcome:
    """What one QA step did.

    Attributes
    ----------
    sequence : pop3d.sequence.Sequence, with the points that were checked
    result : pop3d.qa.report.QaResult
    files : dict name -> Path, every file written
    points : str, which points were checked (``"workspace (pop3d propagation)"`` or ``"published"``)
    predictions : Path or None, the predictions used
    """

    sequence: object
    result: object
    files: dict
    points: str
    predictions: Path | None

    def summary(self) -> dict:
        """JSON-ready summary (the QA summary plus points, predictions and files)."""
        out = dict(self.result.summary)
        out["files"] = {k: str(v) for k, v in self.files.items()}
        return out


def choose_points(seq, choice: str, ws):
    """The sequence with the annotations to check (``choice`` in :data:`POINT_CHOICES`) and their source name.

    Raises
    ------
    Pop3dError
        ``choice="workspace"`` without propagation results.
    """
    if choice not in POINT_CHOICES:
        raise Pop3dError(f"points must be one of {', '.join(POINT_CHOICES)}, got {choice!r}")
    if choice != "published":
        p3, p2, box = ws.read_checked_propagation(seq)  # mapped, CRC-32 checked
        if p3 is not None:
            box = seq.bbox if box is None else box
            return dataclasses.replace(seq, points3d=p3, points2d=p2, bbox=box), "workspace (pop3d propagation)"
        if choice == "workspace":
            raise Pop3dError(f"{seq.path}: no propagation results in the workspace; run `pop3d run` "
                             "first or use --points published")
    return seq, "published"


def _prediction_source(seq, predictions) -> Path | None:
    if predictions is None:
        return None
    if isinstance(predictions, str) and predictions == "auto":
        folder = Path(seq.path) / "Predictions"
        return folder if folder.is_dir() else None
    return Path(predictions)


def _note_inputs(ws, seq, pred_path) -> None:
    from ..io import pipeline_files as pf
    from ..io.layout import sequence_files

    for cam in seq.camera_names:
        for key, p in sequence_files(seq.path, seq.name, cam).items():
            if key in ("intrinsics", "extrinsics", "sync", "keypoint2d", "keypoint3d") and Path(p).exists():
                ws.note_read(p)
    for p in [pf.raw_tracking_path(seq.path)] + [pf.marker_template_path(seq.path, b) for b in seq.birds]:
        if Path(p).exists():
            ws.note_read(p)
    if pred_path is not None:
        files = sorted(pred_path.iterdir()) if pred_path.is_dir() else [pred_path]
        for p in files:
            if p.is_file():
                ws.note_read(p)


def qa_steps(sequence, workspace=None, predictions="auto", mapping=None, camera=None, points: str = "auto",
             cfg=None, plots: bool = True):
    """Run QA on one sequence; a generator of ``(fraction, message)`` returning a :class:`QaOutcome`.

    Parameters
    ----------
    sequence : str or Path, the sequence folder
    workspace : str or Path, optional, default ``<sequence>/POP3DAP_Data``
    predictions : "auto", str or Path, or None
        ``"auto"``: ``<sequence>/Predictions/`` when present; a folder or file; None: none.
    mapping, camera : see :func:`pop3d.qa.predictions.load_predictions`
    points : one of :data:`POINT_CHOICES`
    cfg : pop3d.qa.flags.FlagConfig, optional
    plots : bool, write the PNG plots

    Freed large arrays are reused inside the process while it runs
    (:func:`pop3d.qa.heap.reuse_freed_memory`); the results do not depend on it.
    """
    from .heap import reuse_freed_memory

    with reuse_freed_memory():
        return (yield from _qa_work(sequence, workspace, predictions, mapping, camera, points, cfg, plots))


def _qa_work(sequence, workspace, predictions, mapping, camera, points, cfg, plots):
    """The body of :func:`qa_steps` (same parameters, same progress and outcome)."""
    from ..io.dataset import read_sequence, resolve_sequence_dir
    from ..workspace import Workspace
    from .mocapqa import load_mocap_quality
    from .plots import import_matplotlib_in_background
    from .predictions import load_predictions
    from .report import run_qa

    yield 0.05, "reading the sequence"
    seq_dir = resolve_sequence_dir(sequence)
    ws = Workspace(seq_dir, workspace)
    # the workspace's propagation replaces the published points: then read no table values
    lean = points != "published" and ws.propagation_path.exists()
    seq = read_sequence(seq_dir, tables="none" if lean else "all")
    yield 0.1, "mo-cap quality"
    mocap = load_mocap_quality(seq, ws=ws)  # first: its large transient read meets little else in memory
    seq, source = choose_points(seq, points, ws)
    pred_path = _prediction_source(seq, predictions)
    pred = None
    if pred_path is not None:
        yield 0.3, "reading predictions"
        pred = load_predictions(pred_path, seq.camera_names, seq.birds, seq.species.keypoint_names,
                                seq.n_frames, mapping=mapping, camera=camera)
    if plots:  # beside the flags' first passes, which are numpy's (no GIL), not imports or parsing
        import_matplotlib_in_background()
    _note_inputs(ws, seq, pred_path)
    yield 0.6, "flags"
    result = run_qa(seq, pred, mocap, cfg)
    del pred, mocap  # ~0.3 GiB at 36k frames x 10 birds, which the writers can reuse
    result.summary["points"] = source  # the report says what was checked
    result.summary["predictions"] = None if pred_path is None else str(pred_path)
    yield 0.85, "writing the results"
    files = write_qa_outputs(seq, result, ws, plots=plots)
    return QaOutcome(seq, result, files, source, pred_path)


def write_qa_outputs(seq, result, ws, plots: bool = True) -> dict:
    """Write ``QA/flags.csv``, ``QA/gesd_filter.csv``, ``QA/<T>-CamN-Keypoint2DFiltered.csv``, the plots
    and ``QA/qa_report.json`` (the one writer of QA results).

    The flags, the filtered 2D and the report are one commit (:func:`pop3d.atomic.commit_set`,
    under the workspace lock); the PNG plots are each written atomically, drawn while the
    filtered 2D is encoded and written by threads (matplotlib holds the GIL, the encoder
    and the file writes release it).

    Returns
    -------
    dict name -> Path of every file written
    """
    from concurrent.futures import ThreadPoolExecutor

    from ..atomic import commit_set
    from ..lock import workspace_lock
    from .plots import write_plots

    out = {}
    with workspace_lock(ws.root), commit_set(ws.root) as files:
        with ThreadPoolExecutor(2) as pool:
            filtered = _write_filtered(seq, result, ws, files, pool)
            plot_files = write_plots(seq, result, ws) if plots else {}
            filtered = {name: job.result() for name, job in filtered.items()}
        out["flags"] = ws.write_flags(result.flags, files=files)
        out["gesd_filter"] = ws.write_flags(result.filter_flags, files=files, name="gesd_filter.csv")
        out.update(filtered)
        out.update(plot_files)
        report = dict(result.summary)
        report["files"] = {k: str(v) for k, v in out.items()}
        for p in result.inputs:  # prediction and mo-cap files run_qa read
            if Path(p).exists():
                ws.note_read(p)
        report["provenance"] = ws.provenance("qa", result.summary.get("config"))
        out["report"] = ws.write_qa_report(report, files=files)
    return out


def _write_filtered(seq, result, ws, files, pool) -> dict:
    """Stage ``QA/<T>-CamN-Keypoint2DFiltered.csv`` in ``files``, one job per camera on ``pool``;
    returns ``filtered_<cam>`` -> Future of its Path.

    Each camera is filtered, encoded and streamed block by block (no filtered copy of its
    (F, B, P, 2) points) on its worker's thread alone; with two workers one camera's encoding
    overlaps the other's writing and fsync. The bytes are those of one camera after the other.
    Two encoding threads in all, not two per camera: on two cores the plots, drawn meanwhile on
    the calling thread, then get a core instead of a third of one (writing 3.2-4.1 s instead of
    4.0-4.9 s at 36k frames x 10 birds).
    """
    import numpy as np

    from ..io.csvtable import encode_blocks
    from ..io.layout import columns_2d
    from .report import filtered_point_mask

    blank = filtered_point_mask({**result.masks, **result.filter_masks}, seq.species)[..., None]
    head = (",".join(["", "frame"] + list(columns_2d(seq.birds, seq.point_names))) + "\n").encode()
    frames = np.arange(seq.n_frames)

    def one(c: int) -> Path:
        p = ws.path("QA", f"{seq.name}-{seq.camera_names[c]}-Keypoint2DFiltered.csv")
        with files.open(p, "wb") as fh:
            fh.write(head)
            for chunk in encode_blocks(frames, seq.points2d[c], blank=blank, workers=1):
                fh.write(chunk)
        return p

    return {f"filtered_{cam}": pool.submit(one, c) for c, cam in enumerate(seq.camera_names)}


def step_qa(sequence, **kwargs) -> QaOutcome:
    """:func:`qa_steps` run to the end (same parameters)."""
    gen = qa_steps(sequence, **kwargs)
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            return stop.value
