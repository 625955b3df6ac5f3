"""Which images and bird instances an export contains, and in which split.

Selection works on arrays, per source (sequence), in three steps:

1. *candidates*: selected cameras x frames (range, every N-th) x selected birds with
   at least ``min_keypoints`` labelled keypoints in that view;
2. *exclusion rules* (each counted in ``Selection.excluded``): QA-flagged frames,
   rejected verdicts, mo-cap gaps, boxes overlapping another bird's by more than
   ``max_overlap`` of their area, birds partly outside the image. In crop mode a
   rule drops the instance; in full-frame mode it drops the whole image (a
   training image must not hold a bird with bad labels). A gap of *any* bird of
   the sequence drops a full frame (an untracked bird may be anywhere in it);
3. *sampling* (K random, seeded, or K stratified over pose variation, per
   sequence) and *splitting* (by sequence, bird or blocks of frames), see
   :mod:`pop3d.export.split`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import Pop3dError
from .boxes import box_overlap, export_boxes
from .explain import check_shares, explain_selection
from .sampling import sample_frames
from .split import assign_splits, leakage_from_members, split_members
from .template_status import drop_uncertain

__all__ = ["SelectOptions", "Selection", "select"]

REASONS = ("flagged", "rejected", "gap", "overlap", "partial", "mixed_split", "other_view")


@dataclass
class SelectOptions:
    """Selection parameters (all recorded in the manifest).

    Attributes
    ----------
    cameras, birds : tuple of str or None
        Restrict to these camera names / bird IDs (None = all).
    frame_range : (int, int) or None
        Video frames ``start <= frame < stop``.
    every : int
        Keep frames whose number is a multiple of ``every``.
    n_random, n_stratified : int or None
        Per sequence, keep K random frames (seeded) or K frames spread over pose variation.
    seed : int
        Seed of every random choice (sampling and splits).
    crop : bool
        One image per bird instance (crop) instead of one per camera frame.
    exclude_flagged, exclude_rejected, exclude_gaps, exclude_partial : bool
    max_overlap : float or None
        Largest allowed fraction of a bird's box covered by another's (paper: 0.3).
    include_occluded : bool
        Occluded keypoints (visibility 1) are exported and count for boxes.
    min_keypoints : int
        Labelled keypoints a bird needs in a view to be an instance there.
    box_margin : float
        Box margin as a fraction of the tight box's larger side.
    split_by : {"sequence", "bird", "frame"} or None
    split_fractions : dict of str -> float
        Split names and shares (default train/val/test 0.6/0.3/0.1, as 3D-POP).
    split_block : int
        Frames per block when splitting by frame (adjacent frames stay together);
        made smaller, and said so, when a sequence has too few blocks for the shares.
    exclude_uncertain : bool
        Export keypoints whose template is marked ``uncertain`` in
        ``Data/<trial>.template_status.csv`` as not labelled (v = 0, no 3D).
    whole_frames : bool
        A frame is exported in every selected camera or in none (N6000: a frame
        lists all cameras); a frame excluded in one view is dropped in all
        (counted as ``other_view``).
    """

    cameras: tuple | None = None
    birds: tuple | None = None
    frame_range: tuple | None = None
    every: int = 1
    n_random: int | None = None
    n_stratified: int | None = None
    seed: int = 0
    crop: bool = False
    exclude_flagged: bool = True
    exclude_rejected: bool = True
    exclude_gaps: bool = True
    exclude_partial: bool = True
    max_overlap: float | None = 0.3
    include_occluded: bool = True
    min_keypoints: int = 1
    box_margin: float = 0.1
    split_by: str | None = None
    split_fractions: dict = field(default_factory=lambda: {"train": 0.6, "val": 0.3, "test": 0.1})
    split_block: int = 300
    exclude_uncertain: bool = False
    whole_frames: bool = False

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return asdict(self)


@dataclass
class Selection:
    """The result of :func:`select`.

    Attributes
    ----------
    sources : list of ExportSource
    options : SelectOptions
    images : dict of str -> (N,) arrays
        ``source``, ``camera``, ``row`` (row into the source's frames), ``bird``
        (-1 for a full frame), ``split`` (str).
    instances : dict of str -> (M,) arrays
        ``image`` (index into images), ``bird``.
    boxes : list of (C, F, B, 4) float64
        Export boxes per source (edge coordinates x, y, w, h px).
    labelled : list of (C, F, B, K) bool
        Keypoints that are exported (visibility > 0, or == 2 without occluded).
    excluded : dict of str -> int
        Images (full frames) or instances (crops) dropped by each rule.
    leakage : dict
        See :func:`pop3d.export.split.leakage_report`.
    explain : dict
        Why the export holds what it holds (:mod:`pop3d.export.explain`): keypoints
        placed per sequence, the selection funnel, instances per bird, split notes.
    members : dict
        Per split, the sequences, birds, individuals and recordings of its instances
        (:func:`pop3d.export.split.split_members`; the shards of a batch export merge them).
    """

    sources: list
    options: SelectOptions
    images: dict
    instances: dict
    boxes: list
    labelled: list
    excluded: dict
    leakage: dict
    explain: dict = field(default_factory=dict)
    members: dict = field(default_factory=dict)

    @property
    def splits(self) -> list[str]:
        """Split names present, in option order."""
        present = set(self.images["split"].tolist())
        names = list(self.options.split_fractions) if self.options.split_by else ["all"]
        return [s for s in names if s in present]

    def counts(self) -> dict:
        """Per split: images, instances, sequences, birds."""
        out = {}
        img_split = self.images["split"]
        ii, bb = self.instances["image"], self.instances["bird"]
        for s in self.splits:
            mine = img_split == s
            im = np.flatnonzero(mine)
            inst = mine[ii]
            src = self.images["source"][im]
            width = max(len(s.birds) for s in self.sources) + 1
            pairs = np.unique(self.images["source"][ii[inst]] * width + bb[inst]).tolist()
            birds = {self.sources[k // width].birds[k % width] for k in pairs}
            out[s] = {"images": int(im.size), "instances": int(inst.sum()),
                      "sequences": len(set(src.tolist())), "birds": len(birds)}
        return out


def select(sources, options: SelectOptions | None = None, units: dict | None = None) -> Selection:
    """Apply the selection rules, sampling and splitting to some sequences.

    Parameters
    ----------
    sources : list of ExportSource
    options : SelectOptions, optional
    units : dict, optional
        ``sources`` is one shard of a larger export (``pop3d batch --steps export``):
        the sequence names and bird IDs of the whole export
        (``{"sequences": [...], "birds": [...]}``). Splits are assigned over those, as
        the export of the whole root assigns them; the split shares are checked by the
        merge (one shard may rightly hold a single split).

    Returns
    -------
    Selection

    Raises
    ------
    Pop3dError
        Unknown names, sequences of different body plans, or split shares that
        cannot be honoured (a split with a positive share would get no image).
    """
    opt = options or SelectOptions()
    if not sources:
        raise Pop3dError("export: no sequences to export")
    _check_names(sources, opt, units)
    _check_species(sources)
    if opt.exclude_uncertain:
        sources = [drop_uncertain(s) for s in sources]
    tables, boxes, labelled, funnels = [], [], [], []
    excluded = dict.fromkeys(REASONS, 0)
    for si, src in enumerate(sources):
        keep, box, lab, reasons, funnel = _instances(src, opt)
        for k, v in reasons.items():
            excluded[k] += v
        before = int(keep.any(-1).sum() if not opt.crop else keep.sum())
        keep = _apply_sampling(src, opt, keep, si)
        after = int(keep.any(-1).sum() if not opt.crop else keep.sum())
        funnel["sampled_out"] = before - after
        funnels.append(funnel)
        tables.append(_image_table(si, keep, opt, src))
        boxes.append(box)
        labelled.append(lab)
    images, instances = _concat(tables)
    notes: list[str] = []
    images["split"] = assign_splits(sources, images, instances, opt, notes, units)
    if opt.whole_frames:
        images["split"] = _one_split_per_frame(images, instances)
    mixed = images["split"] == ""
    excluded["mixed_split"] = int(mixed.sum())
    images, instances = _drop_images(images, instances, mixed)
    members = split_members(sources, images, instances)
    sel = Selection(list(sources), opt, images, instances, boxes, labelled, excluded,
                    leakage_from_members(members), members=members)
    sel.explain = explain_selection(sel, funnels, notes)
    if not sel.explain["empty"] and units is None:
        check_shares(sel)
    return sel


def _check_species(sources) -> None:
    """One export holds one body plan (its keypoint list is the format's schema)."""
    plans = {(s.species.name, tuple(s.keypoint_names)) for s in sources}
    if len(plans) > 1:
        names = ", ".join(sorted({f"{s.name} ({s.species.name})" for s in sources}))
        raise Pop3dError(f"export: the sequences have different body plans ({names}); "
                         "export each species separately (--sequences)")


def _check_names(sources, opt, units=None) -> None:
    """Unknown camera or bird names (in the whole export, for a shard) are user mistakes."""
    cams = {c for s in sources for c in s.camera_names} | set((units or {}).get("cameras") or ())
    birds = {b for s in sources for b in s.birds} | set((units or {}).get("birds") or ())
    for kind, wanted, known in (("camera", opt.cameras, cams), ("bird", opt.birds, birds)):
        missing = sorted(set(wanted or ()) - known)
        if missing:
            raise Pop3dError(f"export: unknown {kind}(s) {', '.join(missing)}; "
                             f"known: {', '.join(sorted(known))}")


def _instances(src, opt):
    """Candidate instances and exclusion masks of one source.

    Returns
    -------
    keep : (C, F, B) bool, per instance (crop) or per image broadcast over B (full frame)
    boxes : (C, F, B, 4), labelled : (C, F, B, K), reasons : dict of counts
    funnel : dict, images (full frames) or instances (crops) in the user's subset and
        without enough labelled keypoints there.
    """
    vis = src.visibility
    lab = vis >= (1 if opt.include_occluded else 2)
    box = export_boxes(src.points2d, lab, src.image_sizes, margin=opt.box_margin)
    subset = (_axis_mask(src.camera_names, opt.cameras)[:, None, None]
              & _frame_mask(src.frames, opt)[None, :, None]
              & _axis_mask(src.birds, opt.birds)[None, None, :])          # (C, F, B)
    cand = subset & (lab.sum(axis=-1) >= max(opt.min_keypoints, 1))
    rules = _rules(src, opt, box, lab, cand)
    reasons = {}
    if opt.crop:
        bad = np.zeros_like(cand)
        for name, mask in rules.items():
            reasons[name] = int((cand & mask).sum())
            bad |= mask
        funnel = {"in_subset": int(subset.sum()), "too_few_keypoints": int((subset & ~cand).sum())}
        return cand & ~bad, box, lab, reasons, funnel
    img = cand.any(axis=-1)                                            # (C, F)
    n_sub = int(subset.any(axis=-1).sum())
    funnel = {"in_subset": n_sub, "too_few_keypoints": n_sub - int(img.sum())}
    bad = np.zeros_like(img)
    for name, mask in rules.items():
        m = (mask & cand).any(axis=-1) if mask.ndim == 3 else mask
        reasons[name] = int((img & m).sum())
        bad |= m
    good = img & ~bad
    if opt.whole_frames:
        frame_ok = good.any(axis=0) & ~(img & bad).any(axis=0)          # (F,)
        reasons["other_view"] = int((good & ~frame_ok[None]).sum())
        good = img & frame_ok[None]
    keep = cand & good[..., None]
    return keep, box, lab, reasons, funnel


def _rules(src, opt, box, lab, cand) -> dict:
    """Exclusion masks, (C, F, B) bool, or (C, F) for whole-image rules."""
    C, F, B = cand.shape
    rules = {}
    if opt.exclude_flagged and src.flagged is not None:
        rules["flagged"] = np.broadcast_to(np.asarray(src.flagged)[None, :, None], (C, F, B))
    if opt.exclude_rejected and src.rejected is not None:
        rules["rejected"] = np.broadcast_to((src.rejected & lab.any(0)).any(-1)[None], (C, F, B))
    if opt.exclude_gaps:
        own = np.broadcast_to(src.gap[None], (C, F, B))
        rules["gap"] = own if opt.crop else np.broadcast_to(src.gap.any(-1)[None], (C, F))
    if opt.max_overlap is not None:
        present = lab.any(-1)
        b = np.where(present[..., None], box, np.nan)
        rules["overlap"] = box_overlap(b) > opt.max_overlap
    if opt.exclude_partial:
        rules["partial"] = src.partial
    return rules


def _axis_mask(names, wanted) -> np.ndarray:
    """(N,) bool: names selected (all when ``wanted`` is None)."""
    if wanted is None:
        return np.ones(len(names), dtype=bool)
    return np.isin(np.asarray(names, dtype=object), list(wanted))


def _frame_mask(frames, opt) -> np.ndarray:
    """(F,) bool: frame range and every-N-th rule."""
    m = np.ones(frames.shape, dtype=bool)
    if opt.frame_range is not None:
        lo, hi = opt.frame_range
        m &= (frames >= lo) & (frames < hi)
    if opt.every and opt.every > 1:
        m &= frames % int(opt.every) == 0
    return m


def _apply_sampling(src, opt, keep, si) -> np.ndarray:
    """Keep only the sampled frames (K random / stratified) of a source."""
    if not (opt.n_random or opt.n_stratified):
        return keep
    rows = np.flatnonzero(keep.any(axis=(0, 2)))
    chosen = sample_frames(src, rows, keep, opt, si)
    mask = np.zeros(keep.shape[1], dtype=bool)
    mask[chosen] = True
    return keep & mask[None, :, None]


def _image_table(si, keep, opt, src):
    """Image and instance rows of one source from its keep mask (C, F, B).

    With ``opt.whole_frames`` every selected camera has an image of each kept frame
    (possibly with no bird in it).
    """
    c, f, b = np.nonzero(keep)
    if opt.crop:
        img = {"source": np.full(c.size, si), "camera": c, "row": f, "bird": b}
        inst = {"image": np.arange(c.size), "bird": b}
        return img, inst
    has = keep.any(axis=-1)
    if opt.whole_frames:
        has = _axis_mask(src.camera_names, opt.cameras)[:, None] & has.any(axis=0)[None]
    ic, ifr = np.nonzero(has)
    img = {"source": np.full(ic.size, si), "camera": ic, "row": ifr, "bird": np.full(ic.size, -1)}
    # instance -> image index: images are in (c, f) lexicographic order, as are nonzero's rows.
    key_img = ic * keep.shape[1] + ifr
    inst = {"image": np.searchsorted(key_img, c * keep.shape[1] + f), "bird": b}
    return img, inst


def _one_split_per_frame(images, instances) -> np.ndarray:
    """Whole frames: every image of a frame takes the split of its birds' images.

    A frame whose birds fall in several splits (or in none) gets ``""`` (mixed) in
    all its views.
    """
    names, code = np.unique(images["split"].astype(str), return_inverse=True)
    _, frame = np.unique(images["source"] * (1 << 32) + images["row"], return_inverse=True)
    has = np.zeros(code.size, dtype=bool)
    has[instances["image"]] = True
    lo = np.full(frame.max(initial=-1) + 1, names.size)
    hi = np.full(lo.size, -1)
    np.minimum.at(lo, frame[has], code[has])
    np.maximum.at(hi, frame[has], code[has])
    if names.size == 0:
        return images["split"].copy()
    one = (lo == hi)[frame]
    return np.where(one, names[np.clip(hi, 0, None)][frame], "").astype(object)


def _concat(tables):
    """Concatenate per-source tables, offsetting instance -> image indices."""
    images = {k: [] for k in ("source", "camera", "row", "bird")}
    instances = {"image": [], "bird": []}
    offset = 0
    for img, inst in tables:
        for k in images:
            images[k].append(np.asarray(img[k], dtype=np.int64))
        instances["image"].append(np.asarray(inst["image"], dtype=np.int64) + offset)
        instances["bird"].append(np.asarray(inst["bird"], dtype=np.int64))
        offset += len(img["source"])
    return ({k: np.concatenate(v) for k, v in images.items()},
            {k: np.concatenate(v) for k, v in instances.items()})


def _drop_images(images, instances, drop):
    """Remove images (and their instances) where ``drop`` is True."""
    if not drop.any():
        return images, instances
    new_index = np.cumsum(~drop) - 1
    keep_inst = ~drop[instances["image"]]
    images = {k: v[~drop] for k, v in images.items()}
    instances = {"image": new_index[instances["image"][keep_inst]],
                 "bird": instances["bird"][keep_inst]}
    return images, instances
