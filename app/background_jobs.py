"""The background jobs of the annotation and review tools (run by :class:`app.job_runner.JobRunner` in worker threads).

Each is a generator: it yields ``(fraction, message)`` progress and returns its
result. They touch no widget and no Session: inputs are copies, results are
applied on the GUI thread by :class:`app.annotation_tools.AnnotationTools`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pop3d.annotation.store import AnnotationStore, SetPoints

__all__ = ["template_job", "propagate_job", "qa_job", "gapfill_job", "clicks_copy"]

# The steps are imported inside the jobs (in the worker thread, when a job starts): on top of the
# window's modules pop3d.pipeline.steps costs ~60 ms, pop3d.qa.step ~1.4 s and pop3d.qa.gaps ~0.9 s
# (benchmarks/bench_app_imports.py, min of 3, load 11-17 on 2 cores), and the window needs none of them.


def template_job(seq_path, root, store):
    """Solve the keypoint templates from ``store`` (a copy of the clicks); returns the step's summary."""
    from pop3d.pipeline.steps import load_poses, open_context, step_template

    yield 0.05, "reading the sequence"
    ctx = open_context(seq_path, root)
    yield 0.25, "fitting poses"
    poses = load_poses(ctx)
    yield 0.5, "solving the templates"
    summary = step_template(ctx, store=store, poses=poses)
    frames, xy, _ = store.arrays()
    seen = np.isfinite(xy[..., 0])  # (C, Fa, B, K)
    summary["n_views_frames"] = {
        bird: {k: (int(seen[:, :, b, i].sum()), int(seen[:, :, b, i].any(0).sum()))
               for i, k in enumerate(ctx.seq.species.keypoint_names)} for b, bird in enumerate(ctx.seq.birds)}
    return summary


def propagate_job(seq_path, root, templates_dir):
    """Propagate the templates (of ``templates_dir``, default the workspace) to every frame."""
    from pop3d.pipeline.steps import load_poses, open_context, step_propagate

    yield 0.05, "reading the sequence"
    ctx = open_context(seq_path, root)
    yield 0.2, "poses"
    poses = load_poses(ctx)
    yield 0.4, "propagating"
    return step_propagate(ctx, poses=poses, templates_dir=templates_dir)


def qa_job(seq_path, root):
    """The one QA step (:func:`pop3d.qa.step.qa_steps`: the points export uses, ``Predictions/`` when
    present, the mo-cap checks); returns the flags path and row count."""
    from pop3d.qa.step import qa_steps

    outcome = yield from qa_steps(seq_path, root, plots=False)
    return {"flags": str(outcome.files["flags"]), "rows": len(outcome.result.flags), "points": outcome.points}


def gapfill_job(points3d, species):
    """Fill interior gaps linearly in a copy of (F, B, P, 3) world mm points; returns the FillResult."""
    from pop3d.qa.gaps import fill_gaps

    yield 0.1, "filling gaps"
    return fill_gaps(points3d, "linear", species=species)


def clicks_copy(annotations: AnnotationStore, frames: Sequence[int]) -> AnnotationStore:
    """A new store holding the clicks of ``annotations`` at ``frames`` (the input of :func:`template_job`)."""
    a = annotations
    store = AnnotationStore(a.cameras, a.birds, a.keypoints)
    fr, xy, st = a.arrays(frames)
    entries = [(int(c), int(fr[i]), int(b), int(k), "not_visible" if st[c, i, b, k] == 2 else tuple(xy[c, i, b, k]))
               for c, i, b, k in zip(*st.nonzero())]
    SetPoints(store, entries).redo()
    return store
