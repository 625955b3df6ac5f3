"""The top row's split rule (app.window_layout.split_top): the grid keeps its width, the 3D panel gives way."""

from app.window_layout import SCENE_MIN_WIDTH, split_top


def test_the_3d_panel_takes_what_the_grid_leaves():
    assert split_top(1800, 1100, True) == (1100, 700)
    assert split_top(1400, 1100, True) == (1100, 300)  # a dock opened: the 3D panel gave its room


def test_the_3d_panel_hides_before_the_grid_shrinks():
    assert split_top(1100 + SCENE_MIN_WIDTH - 1, 1100, True) == (1100 + SCENE_MIN_WIDTH - 1, 0)
    assert split_top(600, 1100, True) == (600, 0)
    assert split_top(1800, 1100, False) == (1800, 0)  # hidden by the user (F4)
    assert split_top(-5, 1100, True) == (0, 0)
