"""The template step's outcome in words: per keypoint its status, uncertainty, views, reason and what to do next.

Reads the summary of :func:`pop3d.pipeline.steps.step_template` (``per_bird``:
each keypoint's ``status`` good | uncertain | refused, ``reason``,
``uncertainty_mm`` and ``n_views``, the same as ``Data/<trial>.template_status.csv``)
and says it the way ``pop3d template`` does on the command line. Counts cover the
birds that were annotated (at least one keypoint clicked) only: a bird nobody
clicked is "not annotated", never "0 of 9 placed".

The propagation step's summary is said the same way (:func:`propagation_headline`):
keypoints propagated per bird with a template, the birds without one, and why
nothing was propagated when that is so.

GUI-free: the app's annotation panel shows :func:`template_rows` as a table and
:func:`template_headline` / :func:`propagation_headline` in the status bar.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TemplateRow", "template_rows", "template_headline", "annotated_birds", "next_step",
           "propagation_headline"]


@dataclass(frozen=True)
class TemplateRow:
    """One keypoint of one bird after the template step.

    Attributes
    ----------
    keypoint : str
    status : str
        ``good``, ``uncertain`` or ``refused``.
    uncertainty_mm : float or None
        Template uncertainty (world mm); None where none could be computed.
    n_views : int
        Clicks (views x frames) used in the final solve.
    reason : str
        The step's reason, as the command line prints it.
    next_step : str
        What to do about it ("" when nothing).
    """

    keypoint: str
    status: str
    uncertainty_mm: float | None
    n_views: int
    reason: str
    next_step: str


def next_step(status: str, reason: str) -> str:
    """What to do next about a keypoint with this status and reason ("" when it is good)."""
    if status == "good":
        return ""
    if status == "uncertain":
        return "click it in more views or frames to bring the uncertainty under the good level"
    if reason == "not clicked":
        return "click it in at least two views of one or more frames"
    if "one view of one frame" in reason:
        return "click it in a second view (better: several frames)"
    if "disagrees" in reason:
        return "check its clicks (double click the row to go to one) and fix or delete the wrong ones"
    if "no usable mo-cap pose" in reason:
        return "annotate frames where the bird's markers are tracked"
    if reason.startswith("uncertainty"):
        return "click it in more views (cameras far apart) and more frames"
    return "click it in more views and frames with the bird turned differently"


def annotated_birds(summary: dict) -> list[str]:
    """Birds with at least one clicked keypoint (placed or refused for a reason other than not clicked)."""
    out = []
    for bird, st in (summary.get("per_bird") or {}).items():
        if int(st.get("placed", 0)) + int(st.get("refused", 0)) > 0:
            out.append(bird)
    return out


def template_rows(summary: dict, bird: str) -> list[TemplateRow]:
    """The keypoints of ``bird`` in species order (empty when the summary does not have the bird)."""
    kps = ((summary.get("per_bird") or {}).get(bird) or {}).get("keypoints") or {}
    rows = []
    for name, v in kps.items():
        u = v.get("uncertainty_mm")
        status, reason = str(v.get("status", "refused")), str(v.get("reason", ""))
        rows.append(TemplateRow(name, status, None if u is None else float(u), int(v.get("n_views", 0)),
                                reason, next_step(status, reason)))
    return rows


def template_headline(summary: dict) -> str:
    """One line for the status bar: placed of clicked, over the annotated birds; why when nothing was placed."""
    birds = annotated_birds(summary)
    per = summary.get("per_bird") or {}
    if not birds:
        return summary.get("empty") or "no keypoint clicked: nothing to place"
    placed = sum(int(per[b]["placed"]) for b in birds)
    total = sum(len(per[b].get("keypoints") or {}) for b in birds)
    good = sum(int(per[b].get("good", 0)) for b in birds)
    unc = sum(int(per[b].get("uncertain", 0)) for b in birds)
    refused = sum(int(per[b].get("refused", 0)) for b in birds)
    text = (f"placed {placed} of {total} keypoints of {len(birds)} annotated bird{'s' * (len(birds) != 1)} "
            f"({good} good, {unc} uncertain, {refused} refused)")
    if placed == 0:
        text += "; " + (summary.get("empty") or "click more frames or views")
    elif refused or unc:
        text += "; see the Annotate panel for what to do next"
    return text


def propagation_headline(summary: dict) -> str:
    """One line after ``step_propagate``: the birds with keypoint templates, their frames, those without."""
    if summary.get("empty"):
        return str(summary["empty"])
    per = summary.get("per_bird") or {}
    have = {b: st for b, st in per.items() if int(st.get("keypoints_with_template", 0)) > 0}
    parts = [f"{b}: {st['keypoints_with_template']} keypoints in {st['frames_with_a_keypoint']} of "
             f"{summary.get('frames', '?')} frames" for b, st in have.items()]
    missing = [b for b in per if b not in have]
    text = "; ".join(parts) or "no keypoint propagated"
    if missing:
        text += f"; no template for {', '.join(missing)} (annotate and build the template first)"
    return text
