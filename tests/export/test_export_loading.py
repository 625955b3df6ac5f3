"""Where export keypoints and QA marks come from (workspace vs published files)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from pop3d.errors import FormatError, Pop3dError
from pop3d.export.demo import write_demo_sequence
from pop3d.export.loading import load_source, load_sources, read_verdicts
from pop3d.species import default_species


@pytest.fixture()
def seq_dir(tmp_path):
    return write_demo_sequence(tmp_path / "ds", n_frames=10, n_birds=2, videos=False)


def _shift_csv(src, dst, dx):
    """Copy a published CSV, adding dx to every x column (a stand-in for `pop3d run` output)."""
    import pandas as pd

    df = pd.read_csv(src)
    for col in df.columns:
        if col.endswith("_x"):
            df[col] = df[col] + dx
    df.to_csv(dst, index=False)


def test_propagated_workspace_results_take_precedence(seq_dir):
    pub = load_source(seq_dir)
    assert pub.keypoint_source == "published"
    ann = seq_dir / "POP3DAP_Data" / "Annotation"
    ann.mkdir(parents=True)
    for f in (seq_dir / "Annotation").glob("*-Keypoint2D.csv"):
        _shift_csv(f, ann / f.name, 1.5)
    shutil.copy(seq_dir / "Annotation" / f"{seq_dir.name}-Cam1-Keypoint3D.csv", ann)
    prop = load_source(seq_dir)
    assert prop.keypoint_source == "propagated"
    both = (pub.visibility > 0) & (prop.visibility > 0)
    dx = (prop.points2d - pub.points2d)[both]
    np.testing.assert_allclose(dx[:, 0], 1.5, atol=1e-5)
    np.testing.assert_allclose(dx[:, 1], 0.0, atol=1e-5)
    assert any("POP3DAP_Data" in str(p) for p in prop.inputs)


def test_qa_flags_and_verdicts_are_read(seq_dir):
    qa = seq_dir / "POP3DAP_Data" / "QA"
    qa.mkdir(parents=True)
    (qa / "flags.csv").write_text("frame,bird,body_part,reason,score\n2,450_0107,hd,gesd,3.1\n"
                                  "7,,,,\n")
    (qa / "verdicts.csv").write_text("frame,bird,body_part,verdict\n"
                                     "3,451_0107,hd_beak,rejected\n4,450_0107,bp,reject\n"
                                     "5,450_0107,,accept\n")
    src = load_source(seq_dir)
    assert np.flatnonzero(src.flagged).tolist() == [2, 7]
    names = list(src.keypoint_names)
    assert src.rejected[3, 1].tolist() == [n == "hd_beak" for n in names]
    assert src.rejected[4, 0].tolist() == [n.startswith("bp_") for n in names]
    assert not src.rejected[5].any()


def test_bad_verdicts_name_the_line(tmp_path):
    p = tmp_path / "verdicts.csv"
    p.write_text("frame,bird,body_part,verdict\n1,452_0107,wing,reject\n")
    with pytest.raises(FormatError, match=r"line 2.*body_part"):
        read_verdicts(p, ["452_0107"], default_species(), 10)
    p.write_text("frame,bird,verdict\n1,452_0107,reject\n")
    with pytest.raises(FormatError, match="body_part"):
        read_verdicts(p, ["452_0107"], default_species(), 10)


def test_ground_truth_visibility_is_used(seq_dir):
    est = load_source(seq_dir)
    gt = np.full(est.visibility.shape, 2, dtype=np.int8)
    gt[:, :, 0, 0] = 1
    (seq_dir / "GroundTruth").mkdir()
    np.savez(seq_dir / "GroundTruth" / "visibility.npz", visibility=gt)
    src = load_source(seq_dir)
    assert src.visibility_source == "ground-truth"
    inside = est.visibility > 0
    np.testing.assert_array_equal(src.visibility, np.where(inside, gt, 0))
    # pop3d synth writes booleans (True = seen): hidden in-image points become 1
    np.savez(seq_dir / "GroundTruth" / "visibility.npz", visibility=gt == 2)
    src = load_source(seq_dir)
    np.testing.assert_array_equal(src.visibility, np.where(inside, gt, 0))
    np.savez(seq_dir / "GroundTruth" / "visibility.npz", visibility=gt[:1])
    with pytest.raises(FormatError, match="shape"):
        load_source(seq_dir)


def test_dataset_root_gives_every_sequence(tmp_path):
    root = tmp_path / "root"
    write_demo_sequence(root, 5, 1, videos=False)
    write_demo_sequence(root, 5, 2, videos=False, sequence=2)
    assert [s.name for s in load_sources(root)] == ["Sequence1_n01_01072022",
                                                     "Sequence2_n02_01072022"]
    with pytest.raises(Pop3dError, match="no such"):
        load_sources(tmp_path / "missing")


def test_sequences_are_picked_by_name_or_number(tmp_path):
    root = tmp_path / "root"
    write_demo_sequence(root, 5, 1, videos=False)
    write_demo_sequence(root, 5, 2, videos=False, sequence=2)
    assert [s.name for s in load_sources(root, sequences=["2"])] == ["Sequence2_n02_01072022"]
    assert [s.name for s in load_sources(root, sequences=["Sequence1_n01_01072022"])] == \
        ["Sequence1_n01_01072022"]
    with pytest.raises(Pop3dError, match="unknown sequence"):
        load_sources(root, sequences=["7"])


def test_filtered_2d_is_used_on_request(seq_dir):
    import pandas as pd

    f = seq_dir / "Annotation" / f"{seq_dir.name}-Cam1-Keypoint2DFiltered.csv"
    df = pd.read_csv(f)
    df.loc[3, [c for c in df.columns if c.startswith("450_0107_hd_beak")]] = np.nan
    df.to_csv(f, index=False)
    plain, filt = load_source(seq_dir), load_source(seq_dir, filtered=True)
    beak = list(plain.keypoint_names).index("hd_beak")
    assert plain.visibility[0, 3, 0, beak] > 0 and filt.visibility[0, 3, 0, beak] == 0


def test_manual_fixes_are_laid_over_the_keypoints(seq_dir):
    before = load_source(seq_dir)
    beak = list(before.keypoint_names).index("hd_beak")
    moved = [float(v) for v in before.points3d[4, 1, beak] + np.array([0.0, 0.0, 5.0])]
    qa = seq_dir / "POP3DAP_Data" / "QA"
    qa.mkdir(parents=True)
    (qa / "fixes.csv").write_text("frame,bird,keypoint,x,y,z\n"
                                  f"4,451_0107,hd_beak,{moved[0]!r},{moved[1]!r},{moved[2]!r}\n")
    after = load_source(seq_dir)
    np.testing.assert_allclose(after.points3d[4, 1, beak], moved)
    ok = after.visibility[:, 4, 1, beak] > 0
    proj = np.stack([c.project(moved) for c in after.cameras])
    np.testing.assert_allclose(after.points2d[ok, 4, 1, beak], proj[ok], atol=1e-9)
    assert after.points3d[5, 1, beak].tolist() == before.points3d[5, 1, beak].tolist()


def test_native_propagation_npz_is_read(seq_dir):
    import pop3d
    from pop3d.pipeline.outputs import write_propagation_npz
    from pop3d.pipeline.propagate import Propagation

    seq = pop3d.read_sequence(seq_dir)
    p2 = seq.points2d.copy()
    p2[..., 1] += 0.75
    prop = Propagation(list(seq.birds), list(seq.point_names), np.arange(seq.n_frames),
                       seq.points3d, p2, ~np.isnan(p2[..., 0]), seq.bbox)
    write_propagation_npz(seq_dir / "POP3DAP_Data" / "Annotation" / f"{seq.name}.propagation.npz",
                          prop, seq.camera_names)
    src = load_source(seq_dir)
    assert src.keypoint_source == "propagated"
    kp = seq.points2d[:, :, :, seq.species.keypoint_point_index]
    ok = src.visibility > 0
    np.testing.assert_allclose(src.points2d[ok][:, 1] - kp[ok][:, 1], 0.75, atol=1e-9)
