"""Honest exports: an empty export exits 4 with its reason, the summary says why things
were excluded, and uncertain template keypoints can be left out."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import pop3d

from pop3d.cli import main
from pop3d.export.demo import demo_source, write_demo_sequence
from pop3d.export.loading import load_source
from pop3d.export.select import SelectOptions, select
from pop3d.export.template_status import read_template_status
from pop3d.errors import FormatError


@pytest.fixture()
def seq_dir(tmp_path):
    return write_demo_sequence(tmp_path / "ds", n_frames=10, n_birds=2, videos=False)


def _workspace_without_keypoints(seq_dir, keep=()):
    """Stand-in for a `pop3d run` that placed no keypoint (or only those in ``keep``)."""
    ann = seq_dir / "POP3DAP_Data" / "Annotation"
    ann.mkdir(parents=True, exist_ok=True)
    files = sorted((seq_dir / "Annotation").glob("*-Keypoint2D.csv"))
    files.append(seq_dir / "Annotation" / f"{seq_dir.name}-Cam1-Keypoint3D.csv")
    for f in files:
        df = pd.read_csv(f)
        for col in df.columns[2:]:
            if not any(col.startswith(f"{b}_{k}_") for b, k in keep):
                df[col] = np.nan
        df.to_csv(ann / f.name, index=False)


def _status(seq_dir, rows):
    p = seq_dir / "POP3DAP_Data" / "Data" / f"{seq_dir.name}.template_status.csv"
    p.parent.mkdir(parents=True, exist_ok=True)
    lines = ["bird,keypoint,status,uncertainty_mm,n_views,reason"]
    lines += [f"{b},{k},{s},4.2,6,{'over 3 mm' if s != 'good' else ''}" for b, k, s in rows]
    p.write_text("\n".join(lines) + "\n")
    return p


def test_no_keypoint_placed_exits_4_naming_the_status_file(seq_dir, tmp_path, capsys):
    _workspace_without_keypoints(seq_dir)
    src = load_source(seq_dir)
    status = _status(seq_dir, [(b, k, "refused") for b in src.birds for k in src.keypoint_names])
    rc = main(["export", str(seq_dir), "--format", "coco", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 4
    assert "0 of 18 keypoints placed in the template" in err and str(status) in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "annotations.json").exists()
    rc = main(["export", str(seq_dir), "--format", "coco", "--out", str(tmp_path / "o"),
               "--json"])
    assert rc == 4
    assert json.loads(capsys.readouterr().out)["explain"]["keypoints"][seq_dir.name]["placed"] == 0


def test_dry_run_json_explains_the_empty_export(seq_dir, capsys):
    _workspace_without_keypoints(seq_dir)
    rc = main(["export", str(seq_dir), "--format", "yolo-pose", "--dry-run", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 4
    why = out["explain"]
    k = why["keypoints"][seq_dir.name]
    assert (k["total"], k["placed"], k["keypoint_source"]) == (18, 0, "propagated")
    assert len(k["not_placed"]) == 18
    assert why["funnel"]["in_subset"] == 40 == why["funnel"]["too_few_keypoints"]
    assert why["funnel"]["exported"] == 0 and "0 of 18" in why["empty"]


def test_all_frames_excluded_by_verdicts_exits_4_with_counts(seq_dir, tmp_path, capsys):
    qa = seq_dir / "POP3DAP_Data" / "QA"
    qa.mkdir(parents=True)
    birds = pop3d.read_sequence(seq_dir).birds
    (qa / "verdicts.csv").write_text("frame,bird,body_part,verdict\n" +
                                     "".join(f"{f},{b},,reject\n" for f in range(10) for b in birds))
    rc = main(["export", str(seq_dir), "--format", "coco", "--out", str(tmp_path / "o"),
               "--max-overlap", "-1", "--keep-partial"])
    err = capsys.readouterr().err
    assert rc == 4 and "candidate images excluded: rejected 40" in err and "--keep-rejected" in err
    assert main(["export", str(seq_dir), "--format", "coco", "--dry-run", "--max-overlap", "-1",
                 "--keep-partial", "--keep-rejected"]) == 0


def test_a_bird_without_instances_is_reported_not_a_failure(seq_dir, capsys):
    birds = load_source(seq_dir).birds
    _workspace_without_keypoints(seq_dir, keep=[(birds[0], "hd_beak"), (birds[0], "bp_tail")])
    rc = main(["export", str(seq_dir), "--format", "coco", "--dry-run", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    per = out["explain"]["birds"][seq_dir.name]
    assert per[birds[1]] == 0 and per[birds[0]] > 0
    assert out["explain"]["keypoints"][seq_dir.name]["placed"] == 2
    rc = main(["export", str(seq_dir), "--format", "coco", "--dry-run"])
    text = capsys.readouterr().out
    assert rc == 0 and f"no instance of bird(s) {birds[1]}" in text
    assert "2 of 18 keypoints placed" in text


def test_exclude_uncertain_drops_those_keypoints_everywhere(seq_dir, tmp_path, capsys):
    src = load_source(seq_dir)
    b0, b1 = src.birds
    _status(seq_dir, [(b0, "hd_beak", "uncertain"), (b1, "bp_tail", "uncertain"),
                      (b0, "hd_nose", "good")])
    src = load_source(seq_dir)
    names = list(src.keypoint_names)
    assert src.uncertain[0, names.index("hd_beak")] and src.uncertain.sum() == 2
    opt = SelectOptions(max_overlap=None, exclude_partial=False)
    kept = select([src], opt)
    dropped = select([src], SelectOptions(max_overlap=None, exclude_partial=False,
                                          exclude_uncertain=True))
    assert kept.labelled[0][:, :, 0, names.index("hd_beak")].any()
    assert not dropped.labelled[0][:, :, 0, names.index("hd_beak")].any()
    assert not dropped.labelled[0][:, :, 1, names.index("bp_tail")].any()
    assert dropped.labelled[0][:, :, 1, names.index("hd_beak")].any()
    assert np.isnan(dropped.sources[0].points3d[:, 0, names.index("hd_beak")]).all()
    assert dropped.explain["keypoints"][src.name]["uncertain_dropped"] == 2
    rc = main(["export", str(seq_dir), "--format", "coco", "--out", str(tmp_path / "c"),
               "--no-images", "--exclude-uncertain", "--max-overlap", "-1", "--keep-partial"])
    assert rc == 0
    data = json.loads((tmp_path / "c" / "annotations.json").read_text())
    i = names.index("hd_beak")
    beak_v = {a["bird"]: a["keypoints"][3 * i + 2] for a in data["annotations"]}
    assert beak_v[b0] == 0 and beak_v[b1] > 0


def test_every_keypoint_uncertain_and_dropped_is_empty(seq_dir, capsys):
    src = load_source(seq_dir)
    _status(seq_dir, [(b, k, "uncertain") for b in src.birds for k in src.keypoint_names])
    rc = main(["export", str(seq_dir), "--format", "coco", "--dry-run", "--exclude-uncertain"])
    assert rc == 4
    assert "all 18 placed keypoints are uncertain" in capsys.readouterr().err


def test_template_status_errors_name_the_line(tmp_path):
    p = tmp_path / "s.csv"
    head = "bird,keypoint,status,uncertainty_mm,n_views,reason\n"
    p.write_text(head + "450_0107,hd_beak,good,1.0,3,\n450_0107,hd_eye,maybe,1.0,3,\n")
    with pytest.raises(FormatError, match=r"line 3.*status"):
        read_template_status(p, ("450_0107",), ("hd_beak",))
    p.write_text(head + "999_0107,hd_beak,good,1.0,3,\n")
    with pytest.raises(FormatError, match=r"line 2.*unknown bird"):
        read_template_status(p, ("450_0107",), ("hd_beak",))
    p.write_text("bird,status\n")
    with pytest.raises(FormatError, match="header must be"):
        read_template_status(p, ("450_0107",), ("hd_beak",))


def test_a_user_subset_that_selects_nothing_says_so():
    sel = select([demo_source(10, 2)], SelectOptions(frame_range=(50, 60)))
    assert sel.explain["empty"].startswith("the selection holds no images")


def test_a_sequence_that_contributes_nothing_is_named(tmp_path, capsys):
    write_demo_sequence(tmp_path, n_frames=6, n_birds=1, videos=False)
    second = write_demo_sequence(tmp_path, n_frames=6, n_birds=1, videos=False, sequence=2)
    _workspace_without_keypoints(second)
    rc = main(["export", str(tmp_path), "--format", "coco", "--dry-run", "--max-overlap", "-1",
               "--keep-partial"])
    text = capsys.readouterr().out
    assert rc == 0
    assert f"{second.name}: nothing exported from this sequence" in text
    assert f"{second.name}: 0 of 9 keypoints placed" in text
