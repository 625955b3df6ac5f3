"""Mo-cap of a new species: labels mapped to the plan's bodies and markers, templates from a calm stretch."""

import json

import numpy as np
import pytest

from pop3d.mocap import assign
from pop3d.mocap.vicon import write_vicon_csv
from pop3d.cli import main
from pop3d.errors import FormatError
from pop3d.io.pipeline_files import read_marker_template, read_raw_tracking
from pop3d.mocap import MocapData
from pop3d.species import read_species

PLAN = "resources/species/songbird.toml"  # two bodies of three markers: bp1-bp3, hd1-hd3
BACK = np.array([[0, 0, 0], [21.0, 0, 0], [7, 26, 0]])
HEAD = np.array([[0, 0, 0], [14.0, 0, 0], [4, 11, 9.0]])
OWN = {"bp": ["BackA", "BackB", "BackC"], "hd": ["HeadL", "HeadR", "HeadTop"]}
CALM = slice(200, 300)  # the only stretch where the markers hold still on the body


def _recording(t=500, seed=3):
    """Two finches with the lab's own marker names; markers wobble 2 mm on the body except in CALM."""
    rng = np.random.default_rng(seed)
    labels, cols = [], []
    wobble = np.full((t, 1, 1), 2.0)
    wobble[CALM] = 0.05
    for k, bird in enumerate(("Finch7", "Finch8")):
        for prefix, tmpl in (("bp", BACK), ("hd", HEAD + [0, 0, 40])):
            labels += [f"{bird}:{name}" for name in OWN[prefix]]
            a = np.linspace(0, 3, t) + k
            R = np.stack([np.array([[np.cos(x), -np.sin(x), 0], [np.sin(x), np.cos(x), 0], [0, 0, 1]]) for x in a])
            pos = np.stack([400 * np.cos(a), 300 * np.sin(a), np.full(t, 150.0)], 1)
            cols.append(np.einsum("tij,mj->tmi", R, tmpl) + pos[:, None] + rng.normal(0, 1, (t, 3, 3)) * wobble)
    labels += ["Sync:LED1"]
    pts = np.concatenate(cols + [np.zeros((t, 1, 3))], axis=1)
    return MocapData(labels, pts, np.arange(1, t + 1), 100.0)


def _mapping(path, rows):
    path.write_text("label,body,marker\n" + "".join(f"{a},{b},{c}\n" for a, b, c in rows))
    return path


def _rows():
    return [(f"{bird}:{own}", body, f"{prefix}{i + 1}")
            for bird in ("Finch7", "Finch8") for prefix, body in (("bp", "backpack"), ("hd", "hd"))
            for i, own in enumerate(OWN[prefix])]


def _distances(p):
    i, j = np.triu_indices(len(p), 1)
    return np.linalg.norm(p[i] - p[j], axis=-1)


def test_labels_mapped_to_the_plan_and_templates_from_the_calm_stretch(tmp_path, capsys):
    write_vicon_csv(tmp_path / "trial.csv", _recording())
    _mapping(tmp_path / "map.csv", _rows())
    raw, tdir = tmp_path / "Raw3DTrackingData.csv", tmp_path / "Data"
    assert main(["import-mocap", str(tmp_path / "trial.csv"), "--species", PLAN, "--mapping", str(tmp_path / "map.csv"),
                 "--out", str(raw), "--templates", str(tdir), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["birds"] == ["Finch7", "Finch8"] and s["unassigned"] == ["Sync:LED1"]
    assert s["missing"] == {"Finch7": [], "Finch8": []}
    back = read_raw_tracking(raw)
    assert back.labels[:6] == ["Finch7_bp1", "Finch7_bp2", "Finch7_bp3", "Finch7_hd1", "Finch7_hd2", "Finch7_hd3"]
    names = ["bp1", "bp2", "bp3", "hd1", "hd2", "hd3"]
    for bird in ("Finch7", "Finch8"):
        text = (tdir / f"{bird}.mp").read_text()
        assert text.startswith(f"{bird}_bp1_x=")  # the published .mp layout: <bird>_<marker>_<c>=value
        tmpl = read_marker_template(tdir / f"{bird}.mp", names)
        bp = np.array([tmpl[m] for m in names[:3]])
        hd = np.array([tmpl[m] for m in names[3:]])
        # from the calm stretch: shape within 0.2 mm (the 2 mm wobble elsewhere would leave >= 0.5 mm)
        assert np.abs(_distances(bp) - _distances(BACK)).max() < 0.2
        assert np.abs(_distances(hd) - _distances(HEAD)).max() < 0.2
        np.testing.assert_allclose(bp.mean(0), 0, atol=1e-9)
    # a template that exists is kept unless --rebuild-templates
    (tdir / "Finch8.mp").write_text("Finch8_bp1_x=1.0\n")
    assert main(["import-mocap", str(tmp_path / "trial.csv"), "--species", PLAN, "--mapping",
                 str(tmp_path / "map.csv"), "--templates", str(tdir)]) == 0
    out = capsys.readouterr().out
    assert "kept" in out and (tdir / "Finch8.mp").read_text() == "Finch8_bp1_x=1.0\n"
    assert main(["import-mocap", str(tmp_path / "trial.csv"), "--species", PLAN, "--mapping",
                 str(tmp_path / "map.csv"), "--templates", str(tdir), "--rebuild-templates"]) == 0
    assert (tdir / "Finch8.mp").read_text().count("=") == 18


def test_the_calm_stretch_is_where_markers_hold_still_on_the_body(tmp_path):
    m = _recording()
    plan = read_species(PLAN)
    a = assign.assign_markers(m.labels, plan, assign.read_mapping(_mapping(tmp_path / "map.csv", _rows()), plan))
    for bird in a.birds:
        for body in ("bp", "hd"):
            start = assign.calm_window(m.points[:, a.columns(bird, body)], 100)
            assert abs(start - CALM.start) <= 3


@pytest.mark.parametrize("rows, header, message, line, column", [
    ([("Finch7:BackA", "backpack", "hd1")], "label,body,marker", "not one of the markers bp1, bp2, bp3", 2, "marker"),
    ([("Finch7:BackA", "wing", "bp1")], "label,body,marker", "no rigid body of songbird", 2, "body"),
    ([("Finch7:BackA", "bp", "bp1"), ("Finch7:BackA", "bp", "bp2")], "label,body,marker", "mapped twice", 3, "label"),
    ([("BackA", "bp", "bp1")], "label,body,marker", "has no subject", 2, "label"),
    ([("Finch7:BackA", "bp1")], "label,marker", "the header must be", 1, None),
])
def test_bad_mapping_names_line_and_column(tmp_path, rows, header, message, line, column):
    path = tmp_path / "map.csv"
    path.write_text(header + "\n" + "".join(",".join(r) + "\n" for r in rows))
    with pytest.raises(FormatError, match=message) as exc:
        assign.read_mapping(path, read_species(PLAN))
    assert exc.value.line == line and exc.value.column == column


def test_bad_mapping_is_exit_2(tmp_path, capsys):
    write_vicon_csv(tmp_path / "trial.csv", _recording(t=120))
    _mapping(tmp_path / "map.csv", [("Finch7:BackA", "backpack", "hd9")])
    assert main(["import-mocap", str(tmp_path / "trial.csv"), "--species", PLAN,
                 "--mapping", str(tmp_path / "map.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "map.csv, line 2, column 'marker'" in err[0]
