"""Why an export holds what it holds: counts at every step and the reason for an empty one.

:func:`explain_selection` builds the ``explain`` part of the export summary
(``pop3d export --dry-run --json`` prints it):

- ``keypoints``: per sequence, bird x keypoint pairs in total, placed (a 3D
  position in some frame), uncertain (``Data/<trial>.template_status.csv``) and
  dropped as uncertain, the pairs never placed and the status file;
- ``funnel``: images (full frames) or instances (crops) in the user's subset,
  without enough labelled keypoints, excluded by each rule, sampled out, dropped
  as mixed splits, and exported;
- ``birds``: instances exported per sequence and bird (zeros included);
- ``splits``: requested shares, images per split, notes (adapted block sizes);
- ``empty``: None, or the sentence that says why nothing is exported.

:func:`check_shares` refuses split shares that cannot be honoured.
"""

from __future__ import annotations

import numpy as np

from ..errors import Pop3dError

__all__ = ["explain_selection", "check_shares", "placed_mask"]

_HINTS = {"flagged": "--keep-flagged", "rejected": "--keep-rejected", "gap": "--keep-gaps",
          "overlap": "--max-overlap -1", "partial": "--keep-partial",
          "other_view": "a frame needs every view"}


def placed_mask(src) -> np.ndarray:
    """(B, K) bool: keypoints with a position in some frame (3D, else 2D in some view)."""
    if src.points3d is not None:
        return (~np.isnan(src.points3d).any(axis=-1)).any(axis=0)
    return (~np.isnan(src.points2d).any(axis=-1)).any(axis=(0, 1))


def _keypoints(src, dropped: bool) -> dict:
    placed = placed_mask(src)
    unc = src.uncertain if src.uncertain is not None else np.zeros_like(placed)
    n_unc = int(unc.sum())
    never = [f"{src.birds[b]}/{src.keypoint_names[k]}"
             for b, k in zip(*np.nonzero(~placed & ~(unc & dropped)))]
    return {"total": int(placed.size), "placed": int(placed.sum()) + (n_unc if dropped else 0),
            "uncertain": n_unc, "uncertain_dropped": n_unc if dropped else 0,
            "not_placed": never[:50], "status_file": str(src.status_file) if src.status_file
            else None, "keypoint_source": src.keypoint_source}


def _birds(sel) -> dict:
    out = {}
    im, inst = sel.images, sel.instances
    src_of = im["source"][inst["image"]]
    for si, src in enumerate(sel.sources):
        n = np.bincount(inst["bird"][src_of == si], minlength=len(src.birds))
        out[src.name] = {b: int(c) for b, c in zip(src.birds, n)}
    return out


def explain_selection(sel, funnels: list, notes: list) -> dict:
    """The ``explain`` dictionary of a selection (see the module docstring)."""
    opt = sel.options
    funnel = {k: int(sum(f[k] for f in funnels)) for k in ("in_subset", "too_few_keypoints",
                                                           "sampled_out")}
    funnel["excluded"] = {k: v for k, v in sel.excluded.items() if k != "mixed_split"}
    funnel["mixed_split"] = sel.excluded.get("mixed_split", 0)
    n_img, n_inst = int(sel.images["source"].size), int(sel.instances["image"].size)
    funnel["exported"] = n_inst if opt.crop else n_img
    kp = {s.name: _keypoints(s, opt.exclude_uncertain) for s in sel.sources}
    counts = {s: int((sel.images["split"] == s).sum()) for s in sel.splits}
    requested = dict(opt.split_fractions) if opt.split_by else {"all": 1.0}
    out = {"unit": "instances" if opt.crop else "images", "keypoints": kp, "funnel": funnel,
           "birds": _birds(sel),
           "splits": {"by": opt.split_by, "requested": requested, "images": counts,
                      "notes": list(notes)}}
    out["empty"] = None if n_img and n_inst else _empty_reason(sel, kp, funnel, out["unit"])
    return out


def _empty_reason(sel, kp, funnel, unit) -> str:
    opt = sel.options
    total = sum(k["total"] for k in kp.values())
    placed = sum(k["placed"] for k in kp.values())
    dropped = sum(k["uncertain_dropped"] for k in kp.values())
    files = [k["status_file"] for k in kp.values() if k["status_file"]]
    see = f": see {files[0]}" if len(files) == 1 else (
        f": see the {len(files)} template_status.csv files" if files else "")
    if placed == 0:
        if any(k["keypoint_source"] == "propagated" for k in kp.values()):
            return (f"0 of {total} keypoints placed in the template"
                    f"{see or ' (the summary of pop3d run says why)'}; click them in more "
                    "views and rerun pop3d run")
        return f"0 of {total} keypoints have a position in any frame"
    if placed == dropped:
        return (f"all {placed} placed keypoints are uncertain and --exclude-uncertain drops "
                f"them{see}")
    if funnel["in_subset"] == 0:
        return f"the selection holds no {unit} (--cameras, --birds, --frames, --every)"
    cand = funnel["in_subset"] - funnel["too_few_keypoints"]
    if cand == 0:
        return (f"no bird has {opt.min_keypoints} labelled keypoint(s) in any selected view "
                f"({placed} of {total} keypoints placed)")
    rules = {k: v for k, v in funnel["excluded"].items() if v}
    if rules and funnel["sampled_out"] == 0 and funnel["mixed_split"] == 0:
        why = ", ".join(f"{k} {v} ({_HINTS.get(k, '')})" for k, v in rules.items())
        return f"all {cand} candidate {unit} excluded: {why}"
    if funnel["mixed_split"]:
        return ("every selected full frame holds birds of several splits (--split bird); "
                "use --crop or --split sequence")
    return f"no {unit} left after the selection"


def check_shares(sel) -> None:
    """Refuse split shares that would leave a split with a positive share empty.

    Raises
    ------
    Pop3dError
        Naming the empty split(s), the shares and what to change.
    """
    opt = sel.options
    if not opt.split_by:
        return
    wanted = [s for s, f in opt.split_fractions.items() if f > 0]
    present = set(sel.images["split"].tolist())
    empty = [s for s in wanted if s not in present]
    if not empty:
        return
    shares = "/".join(f"{v:g}" for v in opt.split_fractions.values())
    n = {"sequence": len(sel.sources), "bird": len({b for s in sel.sources for b in s.birds}),
         "frame": 0}[opt.split_by]
    units = {"sequence": f"{n} sequence(s)", "bird": f"{n} bird ID(s)",
             "frame": "the selected frames"}[opt.split_by]
    if opt.split_by == "frame":
        fix = "select more frames, or give --fractions with fewer non-zero shares"
    elif n <= 1:
        fix = "use --split frame"
    else:
        fix = "give --fractions with fewer non-zero shares (e.g. 0.7,0.3,0), or use --split frame"
    raise Pop3dError(f"--split {opt.split_by}: the shares {shares} cannot be honoured: "
                     f"{units} leave split(s) {', '.join(empty)} without images; {fix}")
