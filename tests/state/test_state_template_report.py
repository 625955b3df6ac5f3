"""The template step's outcome in words (pop3d.state.template_report), from a real template build."""

import numpy as np
import pytest

from pop3d.state.template_report import (annotated_birds, next_step, propagation_headline, template_headline,
                                         template_rows)


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    """A template build where bird 0 has three keypoints clicked well and one in a single view; bird 1 none."""
    from pop3d.io.dataset import read_sequence, resolve_sequence_dir
    from pop3d.annotation.store import AnnotationStore, SetPoints
    from pop3d.pipeline.steps import load_poses, open_context, step_template
    from pop3d.synth import synthesize

    root = tmp_path_factory.mktemp("tpl")
    synthesize(root / "data", birds=2, seconds=3, seed=5, resolution=(960, 540), video=False, progress=False)
    path = resolve_sequence_dir(root / "data")
    ctx = open_context(path, root / "ws")
    seq = read_sequence(path)  # with its published tables (the run's context reads none): the clicks come from them
    sp = seq.species
    store = AnnotationStore([c.name for c in seq.cameras], seq.birds, list(sp.keypoint_names))
    frames = list(range(10, seq.points3d.shape[0], 15))[:4]
    entries = [(c, f, 0, k, tuple(seq.points2d[c, f, 0, sp.keypoint_point_index[k]]))
               for f in frames for c in range(len(seq.cameras)) for k in range(3)
               if np.isfinite(seq.points2d[c, f, 0, sp.keypoint_point_index[k]]).all()]
    entries.append((0, frames[0], 0, 3, tuple(seq.points2d[0, frames[0], 0, sp.keypoint_point_index[3]])))
    SetPoints(store, entries).redo()
    return step_template(ctx, store=store, poses=load_poses(ctx)), seq


def test_rows_say_status_reason_and_what_next(summary):
    s, seq = summary
    rows = {r.keypoint: r for r in template_rows(s, seq.birds[0])}
    names = seq.species.keypoint_names
    assert list(rows) == list(names)
    assert rows[names[3]].status == "refused" and "one view of one frame" in rows[names[3]].reason
    assert "second view" in rows[names[3]].next_step
    assert rows[names[0]].status in ("good", "uncertain") and rows[names[0]].uncertainty_mm > 0
    assert rows[names[0]].n_views >= 4
    assert rows[names[5]].reason == "not clicked" and "two views" in rows[names[5]].next_step


def test_counts_cover_annotated_birds_only(summary):
    s, seq = summary
    assert annotated_birds(s) == [seq.birds[0]]
    line = template_headline(s)
    n = len(seq.species.keypoint_names)
    assert f"of {n} keypoints of 1 annotated bird " in line and "1 refused" in line
    assert template_rows(s, "no such bird") == []


def test_nothing_placed_says_why():
    empty = {"per_bird": {"b": {"placed": 0, "refused": 2, "good": 0, "uncertain": 0, "keypoints": {
        "k1": {"status": "refused", "reason": "every click disagrees with the others", "uncertainty_mm": None,
               "n_views": 0}}}}, "empty": "no keypoint placed (2 clicked keypoints refused: ...)"}
    line = template_headline(empty)
    assert line.startswith("placed 0 of 1") and "no keypoint placed" in line
    assert "check its clicks" in template_rows(empty, "b")[0].next_step
    assert template_headline({"per_bird": {}, "empty": None}).startswith("no keypoint clicked")
    assert next_step("good", "anything") == ""


def test_propagation_headline_names_birds_without_a_template():
    s = {"frames": 300, "empty": None, "per_bird": {
        "a": {"keypoints_with_template": 9, "frames_with_a_keypoint": 280, "keypoint_frames": 2500},
        "b": {"keypoints_with_template": 0, "frames_with_a_keypoint": 0, "keypoint_frames": 0}}}
    line = propagation_headline(s)
    assert line.startswith("a: 9 keypoints in 280 of 300 frames") and "no template for b" in line
    assert propagation_headline({"empty": "the propagation has no finite keypoint: x"}).startswith("the propagation")
