"""Species files drive the point layout; malformed files give clear errors."""

import pytest

from pop3d.errors import SpeciesError
from pop3d.species import default_species, read_species, write_species


def test_pigeon_layout_matches_published_order():
    sp = default_species()
    assert sp.point_names[:9] == ("bp1", "bp2", "bp3", "bp4", "bp_leftShoulder", "bp_rightShoulder",
                                  "bp_topKeel", "bp_bottomKeel", "bp_tail")
    assert sp.point_names[9:] == ("hd1", "hd2", "hd3", "hd4", "hd_beak", "hd_nose", "hd_leftEye",
                                  "hd_rightEye")
    assert sp.keypoint_names[0] == "hd_beak" and len(sp.keypoints) == 9
    assert sp.point_is_marker.sum() == 8
    assert list(sp.body_marker_index("hd")) == [9, 10, 11, 12]
    assert sp.point_names[sp.keypoint_point_index[0]] == "hd_beak"
    assert sp.skeleton_index.shape == (11, 2)


def test_round_trip_of_a_custom_species(tmp_path):
    p = tmp_path / "lizard.toml"
    p.write_text("""
name = "lizard"
skeleton = [["bd_snout", "bd_tailbase"]]
[[bodies]]
name = "body"
prefix = "bd"
markers = ["bd1", "bd2", "bd3"]
[[keypoints]]
name = "bd_snout"
body = "bd"
color = "#ff8800"
[[keypoints]]
name = "bd_tailbase"
body = "bd"
""")
    sp = read_species(p)
    assert sp.point_names == ("bd1", "bd2", "bd3", "bd_snout", "bd_tailbase")
    assert sp.keypoints[0].rgb == (255, 136, 0)
    back = read_species(write_species(sp, tmp_path / "copy.toml"))
    assert back == sp


@pytest.mark.parametrize("body, message", [
    ('markers = ["a1", "a2"]', "at least 3 markers"),
    ('markers = "a1"', "must be list"),
])
def test_malformed_bodies(tmp_path, body, message):
    p = tmp_path / "bad.toml"
    p.write_text(f'name = "x"\n[[bodies]]\nname = "a"\nprefix = "a"\n{body}\n')
    with pytest.raises(SpeciesError, match=message) as e:
        read_species(p)
    assert "bad.toml" in str(e.value)


def test_keypoint_on_unknown_body_and_bad_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\n[[bodies]]\nname = "a"\nprefix = "a"\nmarkers = ["a1","a2","a3"]\n'
                 '[[keypoints]]\nname = "b_nose"\nbody = "b"\n')
    with pytest.raises(SpeciesError, match="keypoints #1: body 'b'"):
        read_species(p)
    p.write_text("name = ")
    with pytest.raises(SpeciesError, match="not valid TOML"):
        read_species(p)
    p.write_text('name = "x"\nskeleton = [["a1", "zz"]]\n[[bodies]]\nname = "a"\nprefix = "a"\n'
                 'markers = ["a1","a2","a3"]\n')
    with pytest.raises(SpeciesError, match="skeleton"):
        read_species(p)
    # a top-level key written after a table belongs to that table in TOML: caught
    p.write_text('name = "x"\n[[bodies]]\nname = "a"\nprefix = "a"\nmarkers = ["a1","a2","a3"]\n'
                 'skeleton = []\n')
    with pytest.raises(SpeciesError, match="unknown field 'skeleton'"):
        read_species(p)


@pytest.mark.parametrize("text, message", [
    (b'name = "x"\nbodies = ["hd"]\n', "bodies #1 must be a table"),
    (b'name = "x"\nbodies = 3\n', "must be an array of tables"),
    (b'name = 3\n', "field 'name' must be str"),
    (b'name = "x"\nskeleton = [1]\n[[bodies]]\nname = "a"\nprefix = "a"\nmarkers = ["a1","a2","a3"]\n',
     "edge 1 is not a pair"),
    (b'name = "x"\n[[bodies]]\nname = "a"\nprefix = "a"\nmarkers = ["a1", 2, "a3"]\n', "2 is not a name"),
    (b'name = "x"\n[[bodies]]\nname = "a"\nprefix = "a"\nmarkers = ["a1","a2","a3"]\n'
     b'[[keypoints]]\nname = "a_b"\nbody = "a"\ncolor = 7\n', "color 7"),
    (b'name = "\xff"\n', "not UTF-8"),
    (b'x = ' + b'[' * 5000, "not valid TOML"),
])
def test_type_confusion_and_bad_bytes_give_one_clear_error(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_bytes(text)
    with pytest.raises(SpeciesError, match=message) as e:
        read_species(p)
    assert str(e.value).startswith(str(p)) and "\n" not in str(e.value)
