"""pop3d.export.jsonstream reads a JSON object's lists item by item: the items are exactly
what json.loads of the whole file holds, wherever the blocks cut the text."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pop3d.errors import Pop3dError
from pop3d.export import jsonstream
from pop3d.export.jsonstream import list_items, object_head


def _doc(n=60, seed=0):
    rng = np.random.default_rng(seed)
    return {"info": {"description": "caf\u00e9 \"quoted\" \\ back", "year": 2026},
            "images": [{"id": i, "file_name": f"images/F{i:06d}.jpg", "width": 3840} for i in range(n)],
            "annotations": [{"id": i + 1, "image_id": i // 3, "bbox": [float(v) for v in rng.normal(0, 1e5, 4)],
                             "keypoints": [1.5e-7, -0.0, 12345678901234567890, 2], "iscrowd": 0,
                             "note": None, "ok": True} for i in range(3 * n)],
            "empty": [], "categories": [{"id": 1, "name": "bird", "keypoints": ["hd_beak", "hd_nose"]}]}


@pytest.mark.parametrize("block", [1, 7, 64, 1 << 22])
@pytest.mark.parametrize("indent", [None, 2])
def test_items_equal_the_whole_parse(tmp_path, monkeypatch, block, indent):
    doc = _doc()
    path = tmp_path / "a.json"
    path.write_text(json.dumps(doc, indent=indent), encoding="utf-8")
    monkeypatch.setattr(jsonstream, "_LOOKAHEAD", min(block, 4096) // 2 + 1)
    real = jsonstream._Reader.__init__
    monkeypatch.setattr(jsonstream._Reader, "__init__", lambda self, fh, b=block: real(self, fh, b))
    whole = json.loads(path.read_text(encoding="utf-8"))
    keys, small = object_head(path)
    assert keys == list(whole) and small == {k: v for k, v in whole.items() if k not in ("images", "annotations")}
    for key in ("images", "annotations", "empty", "categories"):
        items = list(list_items(path, key))
        assert json.dumps(items) == json.dumps(whole[key])              # same values, types and key order
    assert list(list_items(path, "absent")) == []


def test_a_cut_number_is_read_whole(tmp_path):
    """Blocks of 4 characters cut '123456' and '1.5e3'; with the look-ahead they are read whole."""
    path = tmp_path / "n.json"
    path.write_text('{"images": [123456, 1.5e3, -7], "x": 0}', encoding="utf-8")
    with open(path, encoding="utf-8") as fh:
        r = jsonstream._Reader(fh, block=4)
        assert next(r.keys()) == "images" and list(r.items()) == [123456, 1500.0, -7]


@pytest.mark.parametrize("text", ['{"images": [1, 2', '{"images": [1 2]}', '[1, 2]', '{"images": {"a": 1}}', ''])
def test_broken_files_name_the_file(tmp_path, text):
    path = tmp_path / "bad.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(Pop3dError, match="bad.json: unreadable shard file"):
        list(list_items(path, "images"))
