"""Selection rules, sampling, splits and the leakage check of pop3d.export."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.errors import Pop3dError
from pop3d.export.demo import demo_source
from pop3d.export.select import SelectOptions, select
from pop3d.export.split import leakage_report, split_units


@pytest.fixture(scope="module")
def src():
    return demo_source(n_frames=40, n_birds=3)


def _frames_of(sel):
    return set(sel.sources[0].frames[sel.images["row"]].tolist())


def test_all_candidates_without_rules(src):
    opt = SelectOptions(max_overlap=None, exclude_partial=False)
    sel = select([src], opt)
    # every (camera, frame) where some bird has a labelled keypoint is one image
    expected = (src.visibility > 0).any(axis=(2, 3)).sum()
    assert sel.images["source"].size == expected
    assert sel.instances["image"].size == ((src.visibility > 0).any(-1)).sum()
    assert sel.splits == ["all"]


def test_cameras_birds_and_frame_range(src):
    opt = SelectOptions(cameras=("Cam2",), birds=("451_0107",), frame_range=(10, 20), every=2,
                        max_overlap=None, exclude_partial=False)
    sel = select([src], opt)
    assert set(sel.images["camera"].tolist()) == {1}
    assert set(sel.instances["bird"].tolist()) == {1}
    assert _frames_of(sel) <= {10, 12, 14, 16, 18}
    assert len(_frames_of(sel)) == 5


def test_unknown_camera_is_a_user_error(src):
    with pytest.raises(Pop3dError, match="unknown camera"):
        select([src], SelectOptions(cameras=("Cam9",)))


def test_flagged_and_rejected_frames_are_excluded():
    s = demo_source(20, 2)
    s.flagged[[3, 4]] = True
    s.rejected[7, 0, 0] = True          # one keypoint of bird 0 rejected at frame 7
    opt = SelectOptions(max_overlap=None, exclude_partial=False)
    full = select([s], opt)
    assert not ({3, 4, 7} & _frames_of(full))
    assert full.excluded["flagged"] == 2 * 4 and full.excluded["rejected"] > 0
    crops = select([s], SelectOptions(crop=True, max_overlap=None, exclude_partial=False))
    at7 = crops.images["row"] == 7
    assert set(crops.images["bird"][at7].tolist()) == {1}   # bird 1 kept in crop mode
    kept = select([s], SelectOptions(exclude_flagged=False, exclude_rejected=False,
                                     max_overlap=None, exclude_partial=False))
    assert {3, 4, 7} <= _frames_of(kept)


def test_gaps_exclude_frames_and_crops():
    s = demo_source(20, 2)
    s.points3d[5, 1, 4:] = np.nan
    s.gap[5, 1] = True
    full = select([s], SelectOptions(max_overlap=None, exclude_partial=False))
    assert 5 not in _frames_of(full)                        # a gap of any bird drops the frame
    crops = select([s], SelectOptions(crop=True, max_overlap=None, exclude_partial=False))
    at5 = crops.images["row"] == 5
    assert at5.any() and set(crops.images["bird"][at5].tolist()) == {0}


def test_overlap_rule_uses_the_fraction_of_the_own_box():
    s = demo_source(10, 2)
    # put bird 1 exactly on bird 0 in frame 2: full overlap everywhere
    s.points2d[:, 2, 1] = s.points2d[:, 2, 0]
    s.visibility[:, 2, 1] = s.visibility[:, 2, 0]
    sel = select([s], SelectOptions(max_overlap=0.3, exclude_partial=False))
    assert 2 not in _frames_of(sel)
    assert sel.excluded["overlap"] >= 1
    loose = select([s], SelectOptions(max_overlap=1.0, exclude_partial=False))
    assert 2 in _frames_of(loose)


def test_partly_outside_birds_are_excluded():
    s = demo_source(10, 1)
    s.partial[0, 3, 0] = True
    sel = select([s], SelectOptions(max_overlap=None))
    pairs = set(zip(sel.images["camera"].tolist(), sel.images["row"].tolist()))
    assert (0, 3) not in pairs and (1, 3) in pairs
    assert sel.excluded["partial"] == 1


def test_partial_flag_is_derived_from_3d(src):
    # demo cameras see every bird fully except where the projection leaves the image
    from pop3d.export.source import in_image_mask
    proj = np.stack([c.project(src.points3d) for c in src.cameras])
    inside = in_image_mask(proj, src.image_sizes)
    expected = inside.any(-1) & ~inside.all(-1)
    np.testing.assert_array_equal(src.partial, expected)


def test_random_sampling_is_seeded_and_per_sequence(src):
    opt = SelectOptions(n_random=7, seed=3, max_overlap=None, exclude_partial=False)
    a, b = _frames_of(select([src], opt)), _frames_of(select([src], opt))
    assert a == b and len(a) == 7
    other = demo_source(40, 3, name="Sequence2_n03_01072022")
    both = select([src, other], opt)
    assert set(src.frames[both.images["row"][both.images["source"] == 0]].tolist()) == a
    c = _frames_of(select([src], SelectOptions(n_random=7, seed=4, max_overlap=None,
                                               exclude_partial=False)))
    assert c != a


def test_stratified_sampling_spreads_over_poses():
    s = demo_source(60, 1)
    # make frames 0..9 a rare pose (head lowered) and the rest one common pose
    s.points3d[10:] = s.points3d[10]
    s.points3d[:10, :, :4, 2] -= 100.0
    sel = select([s], SelectOptions(n_stratified=2, max_overlap=None, exclude_partial=False))
    f = sorted(_frames_of(sel))
    assert len(f) == 2 and f[0] < 10 <= f[1]


def test_split_units_fractions_and_nonempty():
    m = split_units(list(range(10)), {"train": 0.6, "val": 0.3, "test": 0.1}, seed=0)
    counts = {s: list(m.values()).count(s) for s in ("train", "val", "test")}
    assert counts == {"train": 6, "val": 3, "test": 1}
    m3 = split_units(["a", "b", "c"], {"train": 0.8, "val": 0.15, "test": 0.05}, seed=1)
    assert sorted(m3.values()) == ["test", "train", "val"]


def test_split_by_sequence_has_no_leakage():
    srcs = [demo_source(10, 1, name=f"Sequence{i}_n01_01072022", birds=(f"{400 + i}_0107",))
            for i in range(1, 6)]
    sel = select(srcs, SelectOptions(split_by="sequence", max_overlap=None, exclude_partial=False))
    per = {}
    for si, sp in zip(sel.images["source"].tolist(), sel.images["split"].tolist()):
        per.setdefault(si, set()).add(sp)
    assert all(len(v) == 1 for v in per.values())
    assert not sel.leakage["leaks"] and not sel.leakage["sequences"]


def test_split_by_frame_reports_shared_sequences_and_blocks_stay_together(src):
    sel = select([src], SelectOptions(split_by="frame", split_block=4, max_overlap=None,
                                      exclude_partial=False))
    blocks = {}
    for r, sp in zip(sel.images["row"].tolist(), sel.images["split"].tolist()):
        blocks.setdefault(src.frames[r] // 4, set()).add(sp)
    assert all(len(v) == 1 for v in blocks.values())
    assert not sel.explain["splits"]["notes"]          # 40 frames: 10 blocks of 4 suffice
    assert sel.leakage["leaks"]
    assert src.name in next(iter(sel.leakage["sequences"].values()))


def test_split_by_bird_drops_mixed_full_frames_and_keeps_crops(src):
    full = select([src], SelectOptions(split_by="bird", max_overlap=None, exclude_partial=False))
    assert full.excluded["mixed_split"] > 0
    assert not full.leakage["birds"]
    crops = select([src], SelectOptions(split_by="bird", crop=True, max_overlap=None,
                                        exclude_partial=False))
    assert crops.excluded["mixed_split"] == 0
    assert not crops.leakage["birds"] and crops.leakage["sequences"]


def test_leakage_names_same_individual_on_other_days():
    a = demo_source(5, 1, name="Sequence1_n01_01072022", birds=("452_0107",), recording="t1")
    b = demo_source(5, 1, name="Sequence2_n01_04072022", birds=("452_0407",), recording="t1")
    images = {"source": np.array([0, 1]), "split": np.array(["train", "test"], dtype=object)}
    inst = {"image": np.array([0, 1]), "bird": np.array([0, 0])}
    rep = leakage_report([a, b], images, inst)
    assert rep["individuals"] == {"test|train": ["452"]}
    assert rep["recordings"] == {"test|train": ["t1"]}
    assert not rep["birds"] and rep["leaks"]


def test_stratified_sampling_ignores_a_keypoint_never_placed():
    from pop3d.export.sampling import sample_frames

    full = demo_source(40, 1, birds=("452_0107",))
    holed = demo_source(40, 1, birds=("452_0107",))
    holed.points3d[:, :, 0] = np.nan                  # hd_beak never placed
    keep = np.ones((4, 40, 1), dtype=bool)
    rows = np.arange(40)
    opt = SelectOptions(n_stratified=5, seed=2)
    a = sample_frames(holed, rows, keep, opt)
    rnd = sample_frames(holed, rows, keep, SelectOptions(n_random=5, seed=2))
    assert a.size == 5 and not np.array_equal(a, rnd)
    full.points3d = full.points3d[:, :, 1:]
    full.species = type(full.species)(full.species.name, full.species.bodies,
                                      full.species.keypoints[1:], (), ())
    assert np.array_equal(a, sample_frames(full, rows, keep, opt))
