"""Tests of pop3d.video: frame-exact reading, index sidecars, cache, proxies, commands
(the decode worker: tests/video/test_video_worker.py)."""

from __future__ import annotations

import os
import threading
from fractions import Fraction

import numpy as np
import pytest

from pop3d.errors import FormatError, Pop3dError
from pop3d.video import index as vindex
from pop3d.video.index import load_index, sidecar_path
from pop3d.video.reader import VideoReader
from pop3d.video.testvideo import read_barcode, render_test_frame, write_test_video

from video_fixtures import DROP, GOP, N_FRAMES

pytestmark = pytest.mark.video



# -- test videos ------------------------------------------------------------------
@pytest.mark.parametrize("n", [0, 1, 2, 37, 1023, 65535, 2**20 - 1])
def test_barcode_round_trip_at_any_scale(n):
    import cv2

    img = render_test_frame(n, (320, 240))
    assert read_barcode(img) == n
    small = cv2.resize(img, (80, 60), interpolation=cv2.INTER_AREA)
    assert read_barcode(small) == n
    assert read_barcode(img[..., ::-1]) == n  # BGR
    assert read_barcode(img.mean(axis=2).astype(np.uint8)) == n


def test_barcode_rejects_non_test_images():
    rng = np.random.default_rng(3)
    with pytest.raises(ValueError):
        read_barcode(np.zeros((120, 160, 3), np.uint8))
    with pytest.raises(ValueError):
        read_barcode(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8) // 2)


def test_test_video_has_camera_properties(camera_video):
    import av

    with av.open(str(camera_video)) as c:
        s = c.streams.video[0]
        assert s.codec_context.has_b_frames
        packets = [p for p in c.demux(s) if p.pts is not None]
    pts = [p.pts for p in packets]
    assert pts != sorted(pts)  # decode order differs from display order


# -- index ------------------------------------------------------------------------
def test_index_timestamps_keyframes_and_gap(camera_video):
    idx = load_index(camera_video, use_cache=False)
    assert idx.n_frames == N_FRAMES
    assert idx.fps == Fraction(30000, 1001)
    assert idx.size == (320, 240)
    assert np.all(np.diff(idx.pts) > 0)
    assert float(idx.pts[0] * idx.time_base) == pytest.approx(1.5, abs=1e-3)
    assert idx.gaps().tolist() == [DROP]
    assert idx.key_indices.tolist() == list(range(0, N_FRAMES, GOP))
    assert idx.keyframe_before(GOP - 1) == 0 and idx.keyframe_before(GOP) == GOP
    assert idx.times[1] == pytest.approx(1001 / 30000)
    assert idx.index_of_pts(int(idx.pts[17])) == 17 and idx.index_of_pts(-5) == -1


def test_sidecar_is_written_reused_and_invalidated(tmp_path, monkeypatch):
    video = write_test_video(tmp_path / "v.mp4", 20, (64, 48), gop=5)
    first = load_index(video)
    assert sidecar_path(video).exists()

    def fail(path, progress=None):
        raise AssertionError("index rebuilt although the sidecar is valid")

    monkeypatch.setattr(vindex, "build_index", fail)
    again = load_index(video)
    assert np.array_equal(again.pts, first.pts) and again.fps == first.fps
    monkeypatch.undo()
    st = video.stat()
    os.utime(video, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # "modified"
    built = []
    real = vindex.build_index
    monkeypatch.setattr(vindex, "build_index", lambda p, progress=None: built.append(p) or real(p))
    load_index(video)
    assert built == [video]


def test_sidecar_goes_to_cache_dir_when_folder_is_read_only(tmp_path, monkeypatch):
    video = write_test_video(tmp_path / "ro.mp4", 10, (64, 48), gop=5)
    monkeypatch.setenv("POP3D_CACHE_DIR", str(tmp_path / "cache"))
    real = vindex._write_sidecar

    def write(index, target):
        if target.parent == video.parent.resolve():
            raise PermissionError(f"{target}: read-only")
        real(index, target)

    monkeypatch.setattr(vindex, "_write_sidecar", write)
    load_index(video)
    assert not sidecar_path(video).exists()
    assert sidecar_path(video, in_cache=True).exists()
    assert str(tmp_path / "cache") in str(sidecar_path(video, in_cache=True))


def test_missing_and_broken_files_raise_clear_errors(tmp_path):
    with pytest.raises(Pop3dError, match="not found"):
        VideoReader(tmp_path / "nope.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_text("not a video")
    with pytest.raises(FormatError, match="bad.mp4"):
        VideoReader(bad)


# -- reader -----------------------------------------------------------------------
def _assert_reads(reader, order, reference=None):
    for n in order:
        img = reader.read(n)
        assert read_barcode(img) == n, f"asked for frame {n}"
        if reference is not None:
            assert np.array_equal(img, reference[n]), f"pixels of frame {n} differ"


def test_sequential_reads_are_exact(camera_video, reference_frames):
    with VideoReader(camera_video) as r:
        assert (r.n_frames, r.fps, r.size) == (N_FRAMES, Fraction(30000, 1001), (320, 240))
        _assert_reads(r, range(N_FRAMES), reference_frames)
        got = [(n, read_barcode(f.to_ndarray(format="rgb24"))) for n, f in r.frames(30, 45)]
    assert got == [(n, n) for n in range(30, 45)]


def test_random_and_backward_reads_are_exact(camera_video, reference_frames):
    rng = np.random.default_rng(7)
    with VideoReader(camera_video, threads=1) as r:
        _assert_reads(r, rng.integers(0, N_FRAMES, 40), reference_frames)
        _assert_reads(r, range(N_FRAMES - 1, -1, -1), reference_frames)


def test_keyframe_boundaries_and_gap_are_exact(camera_video, reference_frames):
    order = []
    for k in range(GOP, N_FRAMES, GOP):
        order += [k - 1, k, k + 1, k - 2, k, k - 1]
    order += [DROP - 1, DROP, DROP + 1, DROP - 1]
    with VideoReader(camera_video) as r:
        _assert_reads(r, [n for n in order if n < N_FRAMES], reference_frames)


def test_open_gop_video_is_exact(open_gop_video):
    import av

    with av.open(str(open_gop_video)) as c:
        ref = [f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]
    with VideoReader(open_gop_video) as r:
        _assert_reads(r, [9, 10, 19, 8, 20, 29, 30, 31, 29, 59, 0, 39, 40], ref)


def test_read_scales_and_converts(camera_video):
    with VideoReader(camera_video) as r:
        small = r.read(33, size=(160, 120))
        assert small.shape == (120, 160, 3) and small.dtype == np.uint8
        assert read_barcode(small) == 33
        bgr = r.read(33, format="bgr24")
        assert np.array_equal(bgr[..., ::-1], r.read(33))
        assert r.read(34, format="gray").shape == (240, 320)
        assert r.read(35, format="bgra").shape == (240, 320, 4)


def test_out_of_range_frame_is_a_user_error(camera_video):
    with VideoReader(camera_video) as r:
        for n in (-1, N_FRAMES):
            with pytest.raises(Pop3dError, match=f"frame {n} out of range"):
                r.read(n)
        assert read_barcode(r.read(3)) == 3  # still usable


# -- cache ------------------------------------------------------------------------
def _img(n, nbytes=3):
    return np.full((1, 1, nbytes), n % 256, np.uint8)


def test_cache_evicts_farthest_from_cursor_then_least_recent():
    from pop3d.video.cache import FrameCache

    cache = FrameCache(capacity=3)
    cache.cursor = 50
    for n in (48, 49, 50, 51):
        cache.put(n, _img(n))
    assert sorted(cache.keys()) == [49, 50, 51]  # 48 was the farthest
    cache.put(52, _img(52))  # 49 and 51 tie at distance 1 < 52's 2: farthest is 52 itself
    assert sorted(cache.keys()) == [49, 50, 51]
    cache.get(49)  # 51 is now the least recently used of the tied pair
    cache.cursor = 50
    cache.put(50, _img(50))
    cache.capacity = 2
    cache.put(50, _img(50))
    assert sorted(cache.keys()) == [49, 50]
    assert cache.get(51) is None and cache.missing([48, 49, 50]) == [48]


def test_cache_respects_byte_budget():
    from pop3d.video.cache import FrameCache

    cache = FrameCache(capacity=100, max_bytes=10 * 3)
    cache.cursor = 0
    for n in range(20):
        cache.put(n, _img(n))
    assert sorted(cache.keys()) == list(range(10)) and cache.nbytes == 30
    cache.clear()
    assert len(cache) == 0 and cache.nbytes == 0


# -- proxies ----------------------------------------------------------------------
@pytest.fixture(scope="session")
def proxy_video(camera_video, video_dir):
    from pop3d.video.proxy import make_proxy

    calls = []
    path = make_proxy(camera_video, video_dir / "proxies" / "cam-proxy.mp4", width=160,
                      progress=lambda done, total: calls.append((done, total)))
    return path, calls


def test_proxy_frames_are_one_to_one_with_the_original(proxy_video, camera_video):
    import av

    proxy_video, calls = proxy_video
    assert calls[-1] == (N_FRAMES, N_FRAMES) and len(calls) == N_FRAMES
    with av.open(str(proxy_video)) as c:
        assert not c.streams.video[0].codec_context.has_b_frames
    orig = load_index(camera_video)
    with VideoReader(proxy_video) as r:
        assert (r.n_frames, r.size, r.fps) == (N_FRAMES, (160, 120), orig.fps)
        assert r.index.gaps().tolist() == [DROP]
        assert np.allclose(r.index.times, orig.times, atol=1e-3)
        assert r.index.key_indices.tolist() == list(range(0, N_FRAMES, 10))
        rng = np.random.default_rng(11)
        _assert_reads(r, list(range(N_FRAMES - 1, -1, -1)) + list(rng.integers(0, N_FRAMES, 20)))


def test_proxy_cancel_leaves_nothing(camera_video, tmp_path):
    from pop3d.video.proxy import ProxyCancelled, make_proxy

    cancel = threading.Event()

    def progress(done, total):
        if done == 10:
            cancel.set()

    dst = tmp_path / "p" / "x.mp4"
    with pytest.raises(ProxyCancelled):
        make_proxy(camera_video, dst, width=64, progress=progress, cancel=cancel)
    assert not dst.exists() and list(dst.parent.iterdir()) == []


def test_proxy_path_follows_source_size_and_mtime(tmp_path):
    from pop3d.video.proxy import find_proxy, make_proxies, proxy_path
    from pop3d.workspace import Workspace

    video = write_test_video(tmp_path / "seq" / "Videos" / "T-Cam1.mp4", 12, (64, 48), gop=4)
    ws = Workspace(tmp_path / "seq")
    assert find_proxy(ws, video, 32) is None
    (made,) = make_proxies([video], ws, width=32)
    assert made.parent == tmp_path / "seq" / "POP3DAP_Data" / "proxies"
    assert find_proxy(ws, video, 32) == made
    st = video.stat()
    os.utime(video, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert find_proxy(ws, video, 32) is None and proxy_path(ws, video, 32) != made


@pytest.mark.parametrize("size", [(160, 120), (80, 60), (240, 180)])
def test_proxy_pixel_mapping_matches_the_scaled_image(size):
    """A bright square centred at (103.5, 63.5) px lands where scale_pixels says."""
    import av

    from pop3d.video.proxy import from_proxy_px, to_proxy_px
    from pop3d.video.reader import convert_frame

    img = np.zeros((240, 320, 3), np.uint8)
    img[60:68, 100:108] = 255
    frame = av.VideoFrame.from_ndarray(img, format="rgb24").reformat(format="yuv420p")
    small = convert_frame(frame, size, "gray").astype(np.float64)
    yy, xx = np.mgrid[: small.shape[0], : small.shape[1]]
    centroid = np.array([(small * xx).sum(), (small * yy).sum()]) / small.sum()
    expected = to_proxy_px([103.5, 63.5], (320, 240), size)
    assert np.allclose(centroid, expected, atol=0.05)
    assert np.allclose(from_proxy_px(expected, (320, 240), size), [103.5, 63.5])


# -- command line -----------------------------------------------------------------
def test_cli_video_index_json(camera_video, capsys):
    import json

    from pop3d.cli import main

    assert main(["video-index", str(camera_video), "--json"]) == 0
    (rec,) = json.loads(capsys.readouterr().out)["videos"]
    assert rec["frames"] == N_FRAMES and rec["fps_exact"] == "30000/1001"
    assert rec["gaps_after_frames"] == [DROP - 1] and rec["mean_gop"] == GOP
    assert rec["start_time_s"] == pytest.approx(1.5, abs=1e-3)


def test_cli_proxies(tmp_path, monkeypatch, capsys):
    import json

    from pop3d.cli import cmd_video, main

    videos = [write_test_video(tmp_path / f"c{i}.mp4", 8, (64, 48), gop=4) for i in (1, 2)]
    monkeypatch.setattr(cmd_video, "_sequence_videos", lambda seq: videos)
    ws = tmp_path / "ws"
    assert main(["proxies", str(tmp_path), "--width", "32", "--workspace", str(ws), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [p["made"] for p in out["proxies"]] == [True, True]
    for rec in out["proxies"]:
        with VideoReader(rec["proxy"]) as r:
            assert r.size == (32, 24) and read_barcode(r.read(7)) == 7
    assert main(["proxies", str(tmp_path), "--width", "32", "--workspace", str(ws), "--json"]) == 0
    assert [p["made"] for p in json.loads(capsys.readouterr().out)["proxies"]] == [False, False]


def test_cli_user_errors_are_one_line(tmp_path, capsys):
    from pop3d.cli import main

    assert main(["video-index", str(tmp_path / "missing.mp4")]) == 2
    err = capsys.readouterr().err
    assert "missing.mp4" in err and "Traceback" not in err
    assert main(["proxies", str(tmp_path), "--width", "33"]) == 2
    assert "--width" in capsys.readouterr().err


def test_cli_proxies_on_a_written_sequence(tmp_path, capsys):
    """End to end: a sequence in the published layout -> proxies in its workspace."""
    import json

    from pop3d.cli import main
    from pop3d.export.demo import write_demo_sequence

    seq = write_demo_sequence(tmp_path / "root", n_frames=6, n_birds=1, size=(96, 54))
    assert main(["proxies", str(seq), "--width", "48", "--json"]) == 0
    recs = json.loads(capsys.readouterr().out)["proxies"]
    assert len(recs) >= 1
    for rec in recs:
        assert rec["proxy"].startswith(str(seq / "POP3DAP_Data" / "proxies"))
        with VideoReader(rec["video"]) as orig, VideoReader(rec["proxy"]) as prox:
            assert prox.n_frames == orig.n_frames == 6 and prox.size == (48, 28)
            assert [read_barcode(prox.read(n)) for n in (5, 0, 3)] == [5, 0, 3]
