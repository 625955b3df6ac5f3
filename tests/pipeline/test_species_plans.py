"""Any body plan through the method: synth --no-video -> annotate-sim -> run -> validate -> export.

Random plans (seeded): 1-3 rigid bodies of 3-5 markers (a 3-marker body in every
other plan, the minimum for a rigid body), 1-30 keypoints, with or without a
skeleton and left/right pairs, a head in most. The accuracy budget of issue 20:
3D RMSE of the propagated keypoints <= 3 mm at 0.3 mm marker jitter and clicks
sigma 0.5 px at 960x540; and every export format carries the plan's keypoints (COCO
names and skeleton, YOLO-pose ``kpt_shape`` / ``flip_idx``, DLC bodyparts, the 3D-POP
layout read back, N6000 and lift3d keypoint names).
"""

import csv
import json

import numpy as np
import pandas as pd
import pytest
import yaml

import pop3d

from pop3d.pipeline.template import STATUS_COLUMNS
from pop3d.species import Keypoint, RigidBody, Species, default_species, read_species, write_species
from cli_runner import run_in_process as _cli


def random_plan(seed: int) -> Species:
    """A valid random body plan; every other seed has a body with exactly 3 markers."""
    rng = np.random.default_rng(seed)
    nb = int(rng.integers(1, 4))
    head = nb > 1 and rng.random() < 0.7
    bodies = []
    for j in range(nb):
        name, prefix = ("head", "hd") if head and j == nb - 1 else (f"part{j}", f"p{j}")
        n = 3 if (j == nb - 1 and seed % 2 == 0) else int(rng.integers(3, 6))
        bodies.append(RigidBody(name, prefix, tuple(f"{prefix}m{i}" for i in range(1, n + 1))))
    K = int(rng.integers(1, 31))
    kps = tuple(Keypoint(f"{bodies[b].prefix}_k{i}", bodies[b].prefix, f"#{int(rng.integers(0, 2**24)):06x}")
                for i, b in enumerate(rng.integers(0, nb, K)))
    names = [k.name for k in kps]
    skeleton = tuple((names[i], names[j]) for i, j in rng.integers(0, K, (int(rng.integers(0, K + 1)), 2))
                     if i != j) if rng.random() < 0.7 else ()
    perm = rng.permutation(K)
    pairs = tuple((names[perm[2 * i]], names[perm[2 * i + 1]])
                  for i in range(int(rng.integers(0, K // 2 + 1)))) if rng.random() < 0.6 else ()
    return Species(f"plan{seed}", tuple(bodies), kps, skeleton, pairs)


@pytest.mark.parametrize("seed", [2, 3, 4, 5, 6, 7])
def test_random_plan_meets_the_accuracy_budget(tmp_path, seed):
    sp = random_plan(seed)
    plan = write_species(sp, tmp_path / "plan.toml")
    assert read_species(plan) == sp
    rc, _, _ = _cli("synth", tmp_path / "DS", "--birds", 2, "--seconds", 4, "--seed", seed, "--resolution", "960x540",
                 "--no-video", "--species", plan, "--jitter", 0.3)
    assert rc == 0
    seq = next((tmp_path / "DS").glob("*/Sequence*"))
    assert _cli("annotate-sim", seq, "--frames", 8, "--noise-px", 0.5, "--seed", 3)[0] == 0
    rc, out, _ = _cli("run", seq, "--json")
    assert rc == 0, out[-2000:]
    summary = json.loads(out)
    assert summary["template"]["placed"] > 0
    rc, out, _ = _cli("validate", seq, "--json")
    assert rc == 0
    res = json.loads(out)
    assert res["propagation"]["rmse_3d_mm_clean"] <= 3.0, (sp, res["propagation"])
    assert res["template"]["error_mm_max"] <= 10.0, res["template"]
    # the outputs follow the plan: every bird x keypoint in the status file, the plan's points propagated
    with (seq / "POP3DAP_Data" / "Data" / f"{seq.name}.template_status.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == STATUS_COLUMNS
    assert [r[1] for r in rows[1:]] == list(sp.keypoint_names) * 2
    with np.load(seq / "POP3DAP_Data" / "Annotation" / f"{seq.name}.propagation.npz") as z:
        assert z["points3d"].shape[2] == sp.n_points
    _exports_follow_the_plan(sp, seq, tmp_path)


FORMATS = ("coco", "yolo-pose", "yolo", "dlc", "3dpop", "n6000", "lift3d")


def _exports_follow_the_plan(sp, seq, tmp_path):
    """Every export format (no images) exits 0 and carries exactly the plan's keypoints."""
    names = list(sp.keypoint_names)
    out = {}
    for fmt in FORMATS:
        out[fmt] = tmp_path / f"export-{fmt}"
        rc, text, _ = _cli("export", seq, "--format", fmt, "--out", out[fmt], "--no-images", "--json")
        assert rc == 0, (fmt, text[-1000:])
    cat = json.loads((out["coco"] / "annotations.json").read_text())["categories"][0]
    assert cat["keypoints"] == names
    assert cat["skeleton"] == [[names.index(a) + 1, names.index(b) + 1] for a, b in sp.skeleton]
    data = yaml.safe_load((out["yolo-pose"] / "data.yaml").read_text())
    flip = list(range(len(names)))
    for a, b in sp.flip_pairs:
        flip[names.index(a)], flip[names.index(b)] = names.index(b), names.index(a)
    assert data["kpt_shape"] == [len(names), 3] and data["flip_idx"] == flip
    assert any((out["yolo"] / "labels").rglob("*.txt"))
    cfg = yaml.safe_load((out["dlc"] / "config.yaml").read_text())
    assert (cfg["multianimalbodyparts"] if cfg["multianimalproject"] else cfg["bodyparts"]) == names
    df = pd.read_csv(next((out["dlc"] / "labeled-data").rglob("CollectedData_*.csv")), header=[0, 1, 2, 3],
                     index_col=[0, 1, 2])
    assert list(dict.fromkeys(df.columns.get_level_values("bodyparts"))) == names
    back = pop3d.read_sequence(pop3d.find_sequences(out["3dpop"])[0])
    assert tuple(back.point_names) == tuple(sp.point_names) and np.isfinite(back.points3d).any()
    ann = json.loads(next((out["n6000"] / "Annotation").glob("*-3D.json")).read_text())
    assert ann["info"]["Keypoints"] == names
    with np.load(next((out["lift3d"] / "lift3d").rglob("*.npz"))) as z:
        assert z["keypoint_names"].tolist() == names and z["points3d"].shape[-2] == len(names)


def test_three_marker_body_with_dropouts_is_a_gap_not_a_crash(tmp_path):
    """Issue 20: a 3-marker head stopped `run` with LinAlgError; a frame missing one marker is a gap."""
    base = default_species()
    head = RigidBody("head", "hd", ("hd1", "hd2", "hd3"))
    sp = Species("head3", (base.bodies[0], head), base.keypoints, base.skeleton, base.flip_pairs)
    plan = write_species(sp, tmp_path / "head3.toml")
    assert _cli("synth", tmp_path / "DS", "--birds", 2, "--seconds", 4, "--seed", 1, "--resolution", "960x540",
                "--no-video", "--species", plan)[0] == 0
    seq = next((tmp_path / "DS").glob("*/Sequence*"))
    assert _cli("annotate-sim", seq, "--frames", 5, "--noise-px", 0.5, "--seed", 3)[0] == 0
    rc, out, _ = _cli("run", seq, "--json")
    assert rc == 0, out[-2000:]
    summary = json.loads(out)
    with np.load(seq / "POP3DAP_Data" / "Data" / f"{seq.name}.poses.npz") as z:
        t, n = z["t"][:, :, 1], z["n_markers"][:, :, 1]
    assert (n < 3).any(), "the session should have head frames with a marker missing"
    assert np.isnan(t[n < 3]).all() and np.isfinite(t[n == 3]).all()
    assert summary["template"]["placed"] >= 14
    with np.load(seq / "POP3DAP_Data" / "Annotation" / f"{seq.name}.propagation.npz") as z:
        p3 = z["points3d"]
    hd = sp.body_point_index("hd")
    frames_gap = np.isnan(p3[:, :, hd, 0]).all(-1)
    assert frames_gap.any() and np.isfinite(p3[~frames_gap][:, hd[3:]]).any()


def test_pose_variation_planes_follow_the_plan():
    from pop3d._paths import resource_path
    from pop3d.qa.posevar import PLANES, default_planes, pose_variation

    assert default_planes(default_species()) == PLANES
    song = read_species(resource_path("species", "songbird.toml"))
    assert default_planes(song) == PLANES  # it has the pigeon's plane points
    one = read_species(resource_path("species", "one-body.toml"))
    assert default_planes(one) == {"torso": ("tr_neck", "tr_leftShoulder", "tr_rightShoulder")}
    for seed in range(2, 8):
        sp = random_plan(seed)
        pts = np.random.default_rng(seed).normal(0, 50, (20, 2, sp.n_points, 3))
        res = pose_variation(pts, sp)  # never "the species has no point hd_beak"
        assert set(res) == set(default_planes(sp))
        assert all(v.n_valid == 40 for v in res.values())
