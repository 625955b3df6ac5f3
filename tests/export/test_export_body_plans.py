"""Every export format follows the body plan: a 1-body plan (3 markers, 12 keypoints,
skeleton and left/right pairs) and a 2-body plan without skeleton or pairs, through
synth -> annotate-sim -> run -> export."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import yaml

import pop3d
from pop3d.cli import main
from pop3d.species import read_species

ONE_BODY = """name = "vole"
skeleton = [["bd_k1", "bd_k2"], ["bd_k2", "bd_k3"], ["bd_k4", "bd_k5"], ["bd_k11", "bd_k12"]]
flip_pairs = [["bd_k4", "bd_k5"], ["bd_k6", "bd_k7"]]

[[bodies]]
name = "body"
prefix = "bd"
markers = ["bd1", "bd2", "bd3"]
""" + "".join(f'\n[[keypoints]]\nname = "bd_k{i}"\nbody = "bd"\ncolor = "#{20 * i:02x}8040"\n'
              for i in range(1, 13))

TWO_BODIES = """name = "twobody"

[[bodies]]
name = "front"
prefix = "fr"
markers = ["fr1", "fr2", "fr3", "fr4"]

[[bodies]]
name = "rear"
prefix = "re"
markers = ["re1", "re2", "re3", "re4"]
""" + "".join(f'\n[[keypoints]]\nname = "{n}"\nbody = "{n[:2]}"\ncolor = "#ff0000"\n'
              for n in ("fr_a", "fr_b", "re_a", "re_b"))

FORMATS = ("coco", "yolo-pose", "dlc", "3dpop", "n6000", "lift3d")


@pytest.fixture(scope="module", params=[ONE_BODY, TWO_BODIES], ids=["1body-12kp", "2body-bare"])
def exported(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plan")
    plan = tmp / "plan.toml"
    plan.write_text(request.param)
    species = read_species(plan)
    assert main(["synth", str(tmp / "ds"), "--species", str(plan), "--birds", "2", "--seconds",
                 "2", "--seed", "3", "--resolution", "960x540", "--no-video"]) == 0
    seq = pop3d.find_sequences(tmp / "ds")[0]
    assert main(["annotate-sim", str(seq), "--frames", "6", "--noise-px", "0.5", "--seed",
                 "3"]) == 0
    assert main(["run", str(seq)]) == 0
    outs = {}
    for fmt in FORMATS:
        out = tmp / fmt
        assert main(["export", str(seq), "--format", fmt, "--out", str(out), "--no-images",
                     "--split", "frame", "--fractions", "0.5,0.5,0"]) == 0, fmt
        outs[fmt] = out
    return species, seq, outs


def test_coco_category_follows_the_plan(exported):
    species, _, outs = exported
    cat = json.loads((outs["coco"] / "annotations.json").read_text())["categories"][0]
    names = list(species.keypoint_names)
    assert cat["keypoints"] == names and cat["name"] == species.name
    assert cat["skeleton"] == [[names.index(a) + 1, names.index(b) + 1] for a, b in
                               species.skeleton]
    anns = json.loads((outs["coco"] / "annotations.json").read_text())["annotations"]
    assert anns and all(len(a["keypoints"]) == 3 * len(names) for a in anns)


def test_yolo_pose_shape_and_flips_follow_the_plan(exported):
    species, _, outs = exported
    data = yaml.safe_load((outs["yolo-pose"] / "data.yaml").read_text())
    K = len(species.keypoint_names)
    assert data["kpt_shape"] == [K, 3]
    flip = list(range(K))
    names = list(species.keypoint_names)
    for a, b in species.flip_pairs:
        flip[names.index(a)], flip[names.index(b)] = names.index(b), names.index(a)
    assert data["flip_idx"] == flip
    lines = [ln for p in (outs["yolo-pose"] / "labels").rglob("*.txt")
             for ln in p.read_text().splitlines()]
    assert lines and all(len(ln.split()) == 5 + 3 * K for ln in lines)


def test_dlc_bodyparts_and_skeleton_follow_the_plan(exported):
    species, _, outs = exported
    cfg = yaml.safe_load((outs["dlc"] / "config.yaml").read_text())
    names = list(species.keypoint_names)
    parts = cfg["multianimalbodyparts"] if cfg["multianimalproject"] else cfg["bodyparts"]
    assert parts == names
    assert cfg["skeleton"] == [list(e) for e in species.skeleton]
    csv = next((outs["dlc"] / "labeled-data").rglob("CollectedData_pop3d.csv"))
    df = pd.read_csv(csv, header=[0, 1, 2, 3], index_col=[0, 1, 2])
    assert list(dict.fromkeys(df.columns.get_level_values("bodyparts"))) == names


def test_3dpop_layout_reads_back_with_the_plan(exported):
    species, seq, outs = exported
    back = pop3d.read_sequence(pop3d.find_sequences(outs["3dpop"])[0])
    assert back.species.name == species.name
    assert tuple(back.point_names) == tuple(species.point_names)
    assert np.isfinite(back.points3d).any()


def test_n6000_and_lift3d_follow_the_plan(exported):
    species, _, outs = exported
    names = list(species.keypoint_names)
    ann = json.loads(next((outs["n6000"] / "Annotation").glob("*-3D.json")).read_text())
    assert ann["info"]["Keypoints"] == names
    keys = {k for a in ann["Annotations"] for cam in a["CameraData"]
            for kp in cam["Keypoint2D"].values() for k in kp}
    assert keys and keys <= set(names)
    z = np.load(next((outs["lift3d"] / "lift3d").rglob("*.npz")))
    assert z["keypoint_names"].tolist() == names
    assert z["points3d"].shape[-2] == len(names)
    assert z["skeleton"].tolist() == [[names.index(a), names.index(b)] for a, b in
                                      species.skeleton]
