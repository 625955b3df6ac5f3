"""Tests of pop3d.video.crops: exact full-resolution crops, background prefetch, stale work dropped."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from video_fixtures import N_FRAMES

from pop3d.video.crops import CropPrefetcher, crop_at, crop_bounds, crop_key
from pop3d.video.reader import VideoReader
from pop3d.video.testvideo import read_barcode, write_test_video

pytestmark = pytest.mark.video


def test_bounds_pad_the_box_and_stay_inside_the_frame():
    x0, y0, x1, y1 = crop_bounds((100, 50, 40, 20), (320, 240), margin=0.25, min_side=0)
    assert (x0, y0, x1, y1) == (90, 40, 151, 81)  # 10 px (0.25 x 40) on every side, pixel centres
    assert crop_bounds((-30, -30, 60, 60), (320, 240)) == (0, 0, 46, 46)  # -45..45, clipped at 0
    assert crop_bounds((300, 230, 60, 60), (320, 240))[2:] == (320, 240)
    tiny = crop_bounds((160, 120, 2, 2), (320, 240), min_side=48)
    assert tiny[2] - tiny[0] >= 48 and tiny[3] - tiny[1] >= 48
    with pytest.raises(ValueError):
        crop_bounds((np.nan, 0, 1, 1), (320, 240))


def test_crop_is_the_exact_frame_at_full_resolution(camera_video, reference_frames):
    box = (40, 60, 200, 90)
    with VideoReader(camera_video, threads=1) as r:
        for n in (55, 3, 41, 40, 89):  # backward, forward, across the dropped frame
            c = crop_at(r, n, box, camera=2)
            x0, y0, x1, y1 = crop_bounds(box, (320, 240))
            assert (c.camera, c.frame, c.x0, c.y0, c.width, c.height) == (2, n, x0, y0, x1 - x0, y1 - y0)
            assert np.array_equal(c.image, reference_frames[n][y0:y1, x0:x1])
            assert c.key == crop_key(2, n, box)
        top = crop_at(r, 17, (0, 0, 320, 24), margin=0.0)  # the barcode band, whole width
        assert top.width == 320 and read_barcode(top.image) == 17


def test_stop_abandons_a_decode_and_the_reader_stays_exact(camera_video, reference_frames):
    with VideoReader(camera_video, threads=1) as r:
        assert crop_at(r, 70, (10, 10, 50, 50), stop=lambda: True) is None  # 70 is mid-GOP: frames pass first
        c = crop_at(r, 71, (10, 10, 50, 50))
        x0, y0, x1, y1 = crop_bounds((10, 10, 50, 50), (320, 240))
        assert np.array_equal(c.image, reference_frames[71][y0:y1, x0:x1])


@pytest.fixture
def prefetcher(camera_video):
    got = []
    p = CropPrefetcher([camera_video, None], on_crop=got.append, capacity=40, threads=1)
    p.got = got
    yield p
    p.close()


def test_request_delivers_once_then_hits_the_cache(prefetcher):
    box = (0, 0, 320, 30)
    assert prefetcher.request(0, 33, box) is None
    assert prefetcher.wait_idle(30)
    assert [(c.frame, read_barcode(c.image)) for c in prefetcher.got] == [(33, 33)]
    hit = prefetcher.request(0, 33, box)
    assert hit is prefetcher.got[0] and len(prefetcher.got) == 1
    assert prefetcher.get(0, 33, (0.04, 0, 320, 30)) is hit  # boxes equal to 0.1 px share a crop


def test_prefetch_fills_the_cache_without_callbacks_and_skips_cameras_without_video(prefetcher):
    box = (0, 0, 320, 30)
    items = [(0, n, box) for n in (10, 20, 30)] + [(1, 5, box), (0, 40, (np.nan,) * 4)]
    assert prefetcher.prefetch(items) == 3
    assert prefetcher.wait_idle(30)
    assert sorted(k[1] for k in prefetcher.cached()) == [10, 20, 30]
    assert prefetcher.got == []  # prefetching never calls back
    for n in (10, 20, 30):
        assert read_barcode(prefetcher.get(0, n, box).image) == n


def test_replacing_the_prefetch_list_drops_the_stale_items(prefetcher):
    box = (0, 0, 320, 30)
    old = [(0, n, box) for n in range(N_FRAMES - 1, 0, -7)]  # backward: a seek each
    new = [(0, 2, box), (0, 4, box)]
    prefetcher.prefetch(old)
    prefetcher.prefetch(new)
    assert prefetcher.wait_idle(30)
    frames = {k[1] for k in prefetcher.cached()}
    assert {2, 4} <= frames
    assert len(frames - {2, 4}) <= 1  # at most the one in progress when the list changed


def test_a_request_goes_before_the_prefetch_list(camera_video):
    seen = threading.Event()
    decoded_before = []
    p = CropPrefetcher([camera_video], threads=1)
    p.on_crop = lambda c: (decoded_before.append(p.decoded), seen.set())
    try:
        box = (0, 0, 320, 30)
        queued = p.prefetch([(0, n, box) for n in range(N_FRAMES - 1, 0, -3)])
        assert p.request(0, 1, box) is None
        assert seen.wait(30)
        assert decoded_before[0] < queued  # served before the prefetch list was done
        assert p.wait_idle(60) and len(p.cached()) == queued + 1
    finally:
        p.close()


def test_errors_are_reported_and_the_thread_lives_on(tmp_path, camera_video):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"not a video at all")
    errors = []
    p = CropPrefetcher([bad, camera_video], on_error=lambda c, n, e: errors.append((c, n)), threads=1)
    try:
        assert p.request(0, 3, (0, 0, 10, 10)) is None
        assert p.wait_idle(30) and errors == [(0, 3)]
        assert p.request(0, 3, (0, 0, 10, 10)) is None  # not retried on every redraw
        assert p.wait_idle(30) and errors == [(0, 3)]
        p.clear()
        p.request(0, 3, (0, 0, 10, 10))  # clear() forgets the failure: tried again
        assert p.wait_idle(30) and errors == [(0, 3), (0, 3)]
        p.request(1, 3, (0, 0, 320, 30))
        assert p.wait_idle(30) and read_barcode(p.get(1, 3, (0, 0, 320, 30)).image) == 3
    finally:
        p.close()


def test_large_frames_are_cropped_not_scaled(tmp_path):
    path = write_test_video(tmp_path / "big.mp4", 6, size=(1280, 720), gop=3)
    p = CropPrefetcher([path], threads=1)
    try:
        p.prefetch([(0, 4, (600, 300, 100, 60))])
        assert p.wait_idle(60)
        c = p.get(0, 4, (600, 300, 100, 60))
        # 25 px (0.25 x 100) on every side, pixel centres inclusive: source pixels, not scaled
        assert (c.width, c.height) == (151, 111) and c.source_size == (1280, 720)
    finally:
        p.close()
