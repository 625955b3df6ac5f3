"""The GUI-free overlay layer switch board."""

import pytest

from pop3d.state.layers import LAYER_HELP, LAYER_TITLES, LAYERS, Layers, layers_for


def test_layers_emit_only_real_changes():
    lay = Layers()
    seen = []
    lay.changed.connect(lambda n, on: seen.append((n, on)))
    assert lay.names == LAYERS and all(lay.visible(n) for n in LAYERS)
    lay.set_visible("markers", False)
    lay.set_visible("markers", False)
    assert lay.toggle("ids") is False
    assert seen == [("markers", False), ("ids", False)]
    assert lay.as_dict()["markers"] is False and lay.as_dict()["keypoints"] is True
    with pytest.raises(KeyError, match="unknown overlay layer 'nope'"):
        lay.set_visible("nope", True)
    assert set(LAYER_TITLES) == set(LAYERS) == set(LAYER_HELP)


def test_one_shared_layers_per_owner():
    class Owner:
        pass

    a, b = Owner(), Owner()
    assert layers_for(a) is layers_for(a) and layers_for(a) is not layers_for(b)
