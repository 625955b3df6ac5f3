"""ChArUco intrinsics on rendered boards with a known camera (``tests/board_views.py``), and the intrinsics command."""

from __future__ import annotations

import json
import tomllib

import cv2
import numpy as np
import pytest

from pop3d.calib import charuco
from pop3d.errors import Pop3dError
from board_views import SIZE, SPEC, TRUE_DIST, TRUE_K, board_image, board_poses, render_view  # noqa: F401 (bench_calib reads them here)
from cli_runner import run_command as _cli


@pytest.fixture(scope="module")
def board_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("charuco")
    flat = board_image(SPEC.board(), SPEC.squares_x, SPEC.squares_y, SPEC.square_mm)
    rvecs, tvecs = board_poses(14, SPEC.squares_x, SPEC.squares_y, SPEC.square_mm)
    rng = np.random.default_rng(1)
    for i, (r, t) in enumerate(zip(rvecs, tvecs)):
        cv2.imwrite(str(folder / f"view{i}.png"), render_view(flat, r, t, rng=rng))
    return folder


def test_renderer_matches_projectpoints(board_dir):
    """A detected corner sits where cv2.projectPoints puts it (checks the generator)."""
    flat = board_image(SPEC.board(), SPEC.squares_x, SPEC.squares_y, SPEC.square_mm)
    rvecs, tvecs = board_poses(1, SPEC.squares_x, SPEC.squares_y, SPEC.square_mm, seed=5)
    img = render_view(flat, rvecs[0], tvecs[0])
    det = charuco.detect_board(img, SPEC)
    assert det is not None and len(det.ids) > 30
    proj, _ = cv2.projectPoints(SPEC.corners_mm[det.ids], rvecs[0], tvecs[0], TRUE_K, TRUE_DIST)
    err = np.linalg.norm(proj.reshape(-1, 2) - det.corners_px, axis=1)
    assert np.median(err) < 0.15


def test_intrinsics_recovered(board_dir):
    dets, size, n = charuco.detect_source(board_dir, SPEC)
    assert size == SIZE and n == 14 and len(dets) >= 12
    res = charuco.calibrate_intrinsics(dets, SPEC, size)
    assert abs(res.K[0, 0] / TRUE_K[0, 0] - 1) < 0.002
    assert abs(res.K[1, 1] / TRUE_K[1, 1] - 1) < 0.002
    assert np.hypot(res.K[0, 2] - TRUE_K[0, 2], res.K[1, 2] - TRUE_K[1, 2]) < 1.0
    assert res.rms < 0.5
    assert 0.3 < res.coverage <= 1.0
    assert len(res.per_image_rms) == len(res.used)


def test_bad_view_rejected(board_dir):
    dets, size, _ = charuco.detect_source(board_dir, SPEC)
    bad = charuco.Detection("bad", dets[0].corners_px + np.random.default_rng(0).normal(0, 6, dets[0].corners_px.shape),
                            dets[0].ids)
    res = charuco.calibrate_intrinsics(dets + [bad], SPEC, size)
    assert "bad" in res.rejected and "bad" not in res.used
    assert abs(res.K[0, 0] / TRUE_K[0, 0] - 1) < 0.002


def test_select_views_spreads():
    rng = np.random.default_rng(0)
    ids = np.arange(10)
    dets = [charuco.Detection(str(i), rng.uniform(0, 50, (10, 2)) + 10, ids) for i in range(30)]
    dets.append(charuco.Detection("far", rng.uniform(0, 50, (10, 2)) + 1200, ids))
    chosen = charuco.select_views(dets, (1280, 1280), max_views=3)
    assert len(chosen) == 3 and "far" in [d.name for d in chosen]


def test_wrong_board_and_empty_folder(board_dir, tmp_path):
    wrong = charuco.BoardSpec(8, 11, 24.0, 18.75, "DICT_5X5_1000")
    dets, size, _ = charuco.detect_source(board_dir, wrong)
    with pytest.raises(Pop3dError, match="board found in 0 image"):
        charuco.calibrate_intrinsics(dets, wrong, size, source=board_dir)
    with pytest.raises(Pop3dError, match="no images"):
        list(charuco.iter_images(tmp_path))
    (tmp_path / "x.png").write_bytes(b"not a png")
    with pytest.raises(Pop3dError, match="cannot read"):
        list(charuco.iter_images(tmp_path))
    with pytest.raises(Pop3dError, match="dictionary"):
        charuco.BoardSpec(dictionary="DICT_NOPE")
    with pytest.raises(Pop3dError, match="8x11"):
        charuco.parse_squares("8by11")


def test_cli_intrinsics(board_dir, tmp_path):
    out = tmp_path / "calib.toml"
    png = tmp_path / "cov.png"
    r = _cli("calibrate", "intrinsics", board_dir, "--squares", "8x11", "--square-mm", "24",
             "--marker-mm", "18.75", "--dictionary", "DICT_4X4_1000", "--out", out, "--json",
             "--plot", png, "--name", "Cam3")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["n_images"] >= 12 and summary["rms"] < 0.5
    doc = tomllib.loads(out.read_text())
    cams = [v for v in doc.values() if isinstance(v, dict) and "matrix" in v]
    assert len(cams) == 1 and cams[0]["name"] == "Cam3"
    K = np.array(cams[0]["matrix"])
    assert abs(K[0, 0] / TRUE_K[0, 0] - 1) < 0.002 and cams[0]["size"] == [1280, 720]
    assert len(cams[0]["distortions"]) == 5
    assert png.stat().st_size > 1000


def test_cli_intrinsics_bad_input(tmp_path):
    r = _cli("calibrate", "intrinsics", tmp_path / "missing", "--out", tmp_path / "c.toml")
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr


def test_detect_in_video(board_dir, tmp_path):
    import av

    files = sorted(board_dir.glob("*.png"))
    with av.open(str(tmp_path / "board.mp4"), "w") as c:
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = SIZE[0], SIZE[1], "yuv420p"
        s.options = {"crf": "12"}
        for f in files[:6]:
            img = cv2.imread(str(f))
            for pkt in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)
    dets, size, n = charuco.detect_source(tmp_path / "board.mp4", SPEC, step=2)
    assert n == 3 and size == SIZE and [d.name for d in dets] == ["frame 0", "frame 2", "frame 4"][:len(dets)]
    assert len(dets) == 3


def test_legacy_pattern_option():
    """Boards printed with OpenCV < 4.6 (even number of rows) are found only with --legacy."""
    legacy = charuco.BoardSpec(6, 8, 30.0, 22.0, "DICT_4X4_250", legacy=True)
    modern = charuco.BoardSpec(6, 8, 30.0, 22.0, "DICT_4X4_250")
    flat = board_image(legacy.board(), 6, 8, 30.0)
    rv, tv = np.array([0.1, -0.15, 0.05]), np.array([-90.0, -120.0, 600.0])
    img = render_view(flat, rv, tv)
    found = charuco.detect_board(img, legacy)
    assert found is not None and len(found.ids) >= 30
    proj, _ = cv2.projectPoints(legacy.corners_mm[found.ids], rv, tv, TRUE_K, TRUE_DIST)
    assert np.median(np.linalg.norm(proj.reshape(-1, 2) - found.corners_px, axis=1)) < 0.2
    wrong = charuco.detect_board(img, modern)
    assert wrong is None or len(wrong.ids) < len(found.ids) / 2
