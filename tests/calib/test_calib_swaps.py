"""Marker assignment, templates from a calm stretch, label-swap repair."""

import numpy as np
import pytest

from pop3d.mocap import assign, swaps
from pop3d.errors import FormatError, Pop3dError
from pop3d.mocap import MocapData

BP = np.array([[0, 0, 0], [23.4, 0, 0], [6, 35, 0], [15, 12, 22.0]])
HD = np.array([[0, 0, 0], [17, 0, 0], [2, 28, 0], [13, 9, 19.0]])


def _rot(t):
    a, b = 0.01 * t, 0.007 * t
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return Rz @ Rx


def _session(t=600, noise=0.3, seed=0):
    rng = np.random.default_rng(seed)
    labels, cols = [], []
    for bird, off in (("452_0107", 0.0), ("47_0107", 900.0)):
        for body, tmpl, lift in (("bp", BP, 0.0), ("hd", HD, 60.0)):
            for k in range(4):
                labels.append(f"{bird}:{body}{k + 1}")
            R = np.stack([_rot(i + off) for i in range(t)])
            pos = np.stack([np.array([300 * np.sin(i / 50 + off), 200 * np.cos(i / 70), 200 + lift]) for i in range(t)])
            cols.append(np.einsum("tij,mj->tmi", R, tmpl) + pos[:, None] + rng.normal(0, noise, (t, 4, 3)))
    labels += ["sync:LED1", "sync:LED2"]
    pts = np.concatenate(cols + [np.zeros((t, 2, 3))], axis=1)
    return MocapData(labels, pts, np.arange(1, t + 1), 100.0)


def test_assign_by_name_and_mapping(tmp_path):
    m = _session(t=5)
    a = assign.assign_markers(m.labels)
    assert a.birds == ["452_0107", "47_0107"] and a.unassigned == ["sync:LED1", "sync:LED2"]
    assert a.columns("47_0107", "hd").tolist() == [12, 13, 14, 15]
    a2 = assign.assign_markers(["452_0107_bp_bp1", "452_0107_hd1", "x_bp2"])
    assert a2.birds == ["452_0107", "x"] and a2.index[0, 0] == 0 and a2.index[0, 4] == 1
    (tmp_path / "map.csv").write_text("label,bird,marker\nLED_A,b1,bp1\nfoo,b1,hd2\n")
    a3 = assign.assign_markers(["LED_A", "foo", "other"], mapping=assign.read_mapping(tmp_path / "map.csv"))
    assert a3.birds == ["b1"] and a3.index[0, 0] == 0 and a3.index[0, 5] == 1
    (tmp_path / "bad.csv").write_text("name,bird\n")
    with pytest.raises(FormatError, match="label,bird,marker"):
        assign.read_mapping(tmp_path / "bad.csv")
    with pytest.raises(Pop3dError, match="no label matches"):
        assign.assign_markers(["a", "b"])
    with pytest.raises(Pop3dError, match="claimed by both"):
        assign.assign_markers(["b:bp1", "b_bp1"])


def _shape_error(t, ref):
    """Max difference of all inter-marker distances."""
    i, j = np.triu_indices(len(ref), 1)
    return np.abs(np.linalg.norm(t[i] - t[j], axis=-1) - np.linalg.norm(ref[i] - ref[j], axis=-1)).max()


def test_template_from_calm_stretch():
    m = _session()
    m.points[:300, 1] += np.random.default_rng(1).normal(0, 8, (300, 3))   # shaky first half
    m.points[350:360, 2] = np.nan
    a = assign.assign_markers(m.labels)
    s = assign.calm_window(m.points[:, a.columns("452_0107", "bp")], 100)
    assert s >= 300 and not (350 <= s + 99 and s <= 359)
    tmpl = assign.build_templates(m, a)["452_0107"]
    got = np.array([tmpl[f"bp{k}"] for k in range(1, 5)])
    assert _shape_error(got, BP) < 0.3 and np.allclose(got.mean(0), 0, atol=1e-9)


def test_swaps_repaired():
    m = _session()
    truth = m.points.copy()
    a = assign.assign_markers(m.labels)
    bp, hd = a.columns("452_0107", "bp"), a.columns("47_0107", "hd")
    m.points[200:260, [bp[0], bp[2]]] = m.points[200:260, [bp[2], bp[0]]]            # swap bp1 <-> bp3
    m.points[400:420, [hd[1], hd[2], hd[3]]] = m.points[400:420, [hd[2], hd[3], hd[1]]]  # 3-cycle
    m.points[500:505, hd[0]] = np.nan                                                # a gap, no swap
    names = ["bp1", "bp2", "bp3", "bp4", "hd1", "hd2", "hd3", "hd4"]
    one = dict(zip(names, np.vstack([BP - BP.mean(0), HD - HD.mean(0)])))
    templates = {"452_0107": one, "47_0107": one}
    jumps = swaps.distance_jumps(m.points[:, bp])
    assert jumps[200] and jumps[260] and jumps.sum() == 2
    fixed, events, stats = swaps.repair_swaps(m, a, templates)
    ok = np.isfinite(fixed.points)
    np.testing.assert_allclose(fixed.points[ok], truth[ok])
    assert [(e.bird, e.body, e.start_frame, e.end_frame) for e in events] == [
        ("452_0107", "bp", 201, 260), ("47_0107", "hd", 401, 420)]
    assert events[0].labels_after == ["452_0107:bp3", "452_0107:bp2", "452_0107:bp1", "452_0107:bp4"]
    assert stats["452_0107/bp"]["frames_changed"] == 60
    assert np.isnan(fixed.points[500:505, hd[0]]).all()


def test_hidden_marker_near_symmetric_is_reported_not_guessed():
    tmpl = np.array([[0, 0, 0], [17, 0, 0], [3, 24, 0], [10, 8, 15.0]])  # two triangles alike
    pts = np.tile(tmpl, (10, 1, 1))
    pts[:, [1, 2, 3]] = pts[:, [2, 3, 1]]
    pts[:, 0] = np.nan          # 3 markers seen: two labellings fit within 1.5 mm
    perm, before, after, amb = swaps.best_labelling(pts + np.random.default_rng(0).normal(0, 0.3, pts.shape), tmpl)
    assert amb.all() and (perm == np.arange(4)).all()


def test_two_markers_seen_is_ambiguous_not_changed():
    tmpl = BP - BP.mean(0)
    pts = np.tile(tmpl, (10, 1, 1))
    pts[:, 2:] = np.nan
    pts[:, [0, 1]] = pts[:, [1, 0]]
    perm, before, after, amb = swaps.best_labelling(pts, tmpl)
    assert (perm == np.arange(4)).all()          # a 2-marker swap cannot be seen from distances


def test_report(tmp_path):
    e = swaps.SwapEvent("b", "bp", 3, 9, ["b:bp1", "b:bp2"], ["b:bp2", "b:bp1"], 12.0, 0.4)
    swaps.write_swap_report(tmp_path / "r.csv", [e])
    text = (tmp_path / "r.csv").read_text().splitlines()
    assert text[1] == "b,bp,3,9,b:bp1 b:bp2,b:bp2 b:bp1,12.00,0.40"


def test_cli_import_and_repair(tmp_path, capsys):
    import json

    from pop3d.mocap.vicon import write_vicon_csv
    from pop3d.cli import main
    from pop3d.io.pipeline_files import read_raw_tracking

    m = _session()
    truth = m.points.copy()
    a = assign.assign_markers(m.labels)
    bp = a.columns("47_0107", "bp")
    m.points[450:480, [bp[1], bp[3]]] = m.points[450:480, [bp[3], bp[1]]]
    write_vicon_csv(tmp_path / "trial.csv", m, extra_sections=True)
    raw, tdir = tmp_path / "Raw3DTrackingData.csv", tmp_path / "Data"
    assert main(["import-mocap", str(tmp_path / "trial.csv"), "--out", str(raw), "--templates", str(tdir), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["birds"] == ["452_0107", "47_0107"] and s["unassigned"] == ["sync:LED1", "sync:LED2"]
    assert (tdir / "47_0107.mp").exists() and read_raw_tracking(raw).labels[0] == "452_0107_bp1"
    kept = read_raw_tracking(raw)
    assert kept.labels[-2:] == ["sync_LED1", "sync_LED2"]  # the sync object stays usable for sync
    from pop3d.cli.cmd_sync import sync_columns

    assert sync_columns(kept.labels, "sync") == [16, 17]
    np.testing.assert_allclose(kept.points[:, -2:], m.points[:, -2:], atol=1e-3)
    fixed = tmp_path / "fixed.csv"
    assert main(["repair-swaps", str(raw), "--templates", str(tdir), "--out", str(fixed),
                 "--report", str(tmp_path / "swaps.csv"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert [(e["bird"], e["body"], e["start_frame"], e["end_frame"]) for e in s["events"]] == [("47_0107", "bp", 451, 480)]
    back = read_raw_tracking(fixed)
    np.testing.assert_allclose(back.points, truth, atol=1e-3)  # the sync columns pass through repairs too
    assert main(["import-mocap", str(tmp_path / "nope.csv")]) == 2
    assert "not found" in capsys.readouterr().err
