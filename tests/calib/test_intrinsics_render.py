"""The board views of ``pop3d synth --raw`` show the board that the intrinsics are calibrated against.

The views are rendered with a synth camera's true lens (``pop3d/synth/raw.py``); a
ChArUco corner found in them must sit where ``cv2.projectPoints`` puts the board
corner of :class:`pop3d.calib.charuco.BoardSpec`, else the calibration fits the
renderer's error (at 3840x2160 the principal point was 0.7-1.2 px off).
"""

from __future__ import annotations

import copy

import cv2
import numpy as np
import pytest

from pop3d.calib import charuco
from pop3d.synth import raw
from pop3d.synth.rig import make_rig

SPEC = charuco.BoardSpec()


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Six views of one synth camera at 2560x1440 (a fractional square side on the flat board), with their poses."""
    cam = make_rig(np.random.default_rng(4), (2560, 1440))[1]
    rng = np.random.default_rng(7)
    rvecs, tvecs = raw.board_poses(6, SPEC, cam, copy.deepcopy(rng))  # the poses write_board_views draws
    folder = tmp_path_factory.mktemp("board")
    paths = raw.write_board_views(folder, cam, SPEC, 6, rng)
    return cam, paths, rvecs, tvecs


def test_corners_found_where_the_lens_projects_them(rendered):
    """Detected corners are within 0.12 px rms of the true projections, with no common offset (before: 0.18, -0.09)."""
    cam, paths, rvecs, tvecs = rendered
    errs = []
    for path, r, t in zip(paths, rvecs, tvecs):
        det = charuco.detect_board(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), SPEC, path.name)
        assert det is not None and len(det.ids) >= 20
        proj, _ = cv2.projectPoints(SPEC.corners_mm[det.ids], r, t, cam.K, cam.dist)
        errs.append(det.corners_px - proj.reshape(-1, 2))
    err = np.concatenate(errs)
    assert np.all(np.abs(err.mean(axis=0)) < 0.03), err.mean(axis=0)
    assert np.sqrt(np.mean(np.sum(err ** 2, axis=1))) < 0.12


@pytest.mark.parametrize("min_px_per_mm", [8.0, 11.045, 14.727, 22.091])
def test_flat_board_squares_are_whole_pixels(min_px_per_mm):
    """The flat board's chessboard corners lie at ``corners_mm * px_per_mm`` (pixel centres: - 0.5)."""
    flat, px_per_mm = raw.flat_board(SPEC, min_px_per_mm)
    assert px_per_mm >= min_px_per_mm
    assert flat.shape == (round(SPEC.squares_y * SPEC.square_mm * px_per_mm),
                          round(SPEC.squares_x * SPEC.square_mm * px_per_mm))
    blurred = cv2.GaussianBlur(flat, (0, 0), 1.5)
    expect = (SPEC.corners_mm[:, :2] * px_per_mm - 0.5).astype(np.float32).reshape(-1, 1, 2)
    found = expect.copy()
    cv2.cornerSubPix(blurred, found, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5))
    assert np.abs(found - expect).max() < 0.02
