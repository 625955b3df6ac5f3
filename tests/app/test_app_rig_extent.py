"""The 3D panel's arena: the (x, y) box of the camera centres and every fully finite point."""

import numpy as np
import pytest

pytest.importorskip("vtkmodules")


def test_the_extent_skips_points_with_any_missing_or_infinite_coordinate():
    from app.vtk_rig import _xy_extent

    rng = np.random.default_rng(4)
    pts = rng.normal(0, 500, size=(1000, 3))
    pts[::7, 2] = np.nan  # z missing: the point does not count, though x and y are finite
    pts[3] = [1e6, -1e6, np.inf]
    pts[5, 0] = np.nan
    keep = pts[np.isfinite(pts).all(1), :2]
    lo, hi = _xy_extent(pts)
    np.testing.assert_array_equal(lo, keep.min(0))
    np.testing.assert_array_equal(hi, keep.max(0))
    assert np.isnan(_xy_extent(np.full((4, 3), np.nan))[0]).all() and np.isnan(_xy_extent(np.zeros((0, 3)))[1]).all()
