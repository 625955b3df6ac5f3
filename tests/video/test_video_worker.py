"""Tests of pop3d.video.worker.DecodeWorker: exact frames, read-ahead, newest request wins."""

from __future__ import annotations

import threading

import pytest

from pop3d.errors import FormatError
from pop3d.video.testvideo import read_barcode

from video_fixtures import N_FRAMES

pytestmark = pytest.mark.video

# -- worker -----------------------------------------------------------------------
@pytest.fixture
def worker(camera_video):
    from pop3d.video.worker import DecodeWorker

    delivered = []
    w = DecodeWorker(camera_video, camera=3, view_size=(160, 120), read_ahead=8, read_behind=5,
                     cache_frames=30, threads=1,
                     on_frame=lambda c, n, img: delivered.append((c, n, read_barcode(img))))
    w.delivered = delivered
    yield w
    w.close()


def _assert_cache_exact(w):
    for n in w.cache.keys():
        img = w.cache.get(n)
        assert img.shape == (120, 160, 3) and read_barcode(img) == n


def test_worker_delivers_exact_frames_via_callback(worker):
    assert (worker.n_frames, worker.size, worker.view_size) == (N_FRAMES, (320, 240), (160, 120))
    worker.wait_idle(30)
    assert worker.request(61) is None
    assert worker.wait_idle(30)
    assert worker.delivered == [(3, 61, 61)]
    img = worker.request(61)  # now cached: returned at once, no callback
    assert read_barcode(img) == 61 and len(worker.delivered) == 1


def test_worker_reads_ahead_in_the_stepping_direction(worker):
    worker.read(30)
    assert worker.wait_idle(30)
    assert set(range(30 - 5, 30 + 8 + 1)) <= set(worker.cache.keys())
    worker.read(70)
    worker.read(69)  # stepping backward: the long window is now behind
    assert worker.wait_idle(30)
    assert set(range(69 - 8, 69 + 5 + 1)) <= set(worker.cache.keys())
    _assert_cache_exact(worker)
    for n in range(69, 60, -1):  # backward steps are cache hits
        assert read_barcode(worker.request(n)) == n


def test_newest_request_wins(camera_video):
    from pop3d.video.worker import DecodeWorker

    gate, delivered = threading.Event(), []

    def on_frame(c, n, img):
        delivered.append(n)
        gate.wait(30)  # hold the worker busy while requests pile up

    w = DecodeWorker(camera_video, on_frame=on_frame, read_ahead=2, read_behind=2,
                     cache_frames=10, threads=1)
    try:
        w.request(5)
        while not delivered:
            threading.Event().wait(0.005)
        for n in (60, 61, 62, 80, 20):
            assert w.request(n) is None
        gate.set()
        assert w.wait_idle(30)
        assert delivered == [5, 20]
        assert 60 not in w.cache and 80 not in w.cache
    finally:
        gate.set()
        w.close()


def test_worker_full_resolution_and_view_size_change(worker):
    full = worker.read(44, full=True)
    assert full.shape == (240, 320, 3) and read_barcode(full) == 44
    worker.set_view_size((80, 60))
    small = worker.read(45)
    assert small.shape == (60, 80, 3) and read_barcode(small) == 45
    worker.wait_idle(30)
    assert all(worker.cache.get(n).shape == (60, 80, 3) for n in worker.cache.keys())


def test_worker_reports_errors_and_closes_in_its_own_thread(worker, monkeypatch):
    errors, closed_in = [], []
    worker.on_error = lambda c, n, exc: errors.append((c, n, str(exc)))

    def broken_walk(n):
        raise FormatError(worker.path, f"frame {n} is broken")
        yield  # pragma: no cover

    worker.wait_idle(30)
    monkeypatch.setattr(worker._reader, "walk", broken_walk)
    with pytest.raises(FormatError, match="frame 77 is broken"):
        worker.read(77)
    assert errors[0][:2] == (3, 77)
    real_close = worker._reader.close
    monkeypatch.setattr(worker._reader, "close",
                        lambda: closed_in.append(threading.current_thread().name) or real_close())
    worker.close()
    assert not worker._thread.is_alive()
    assert closed_in == ["DecodeWorker-3"]


def test_worker_rejects_cache_smaller_than_window(camera_video):
    from pop3d.video.worker import DecodeWorker

    with pytest.raises(ValueError, match="read-ahead window"):
        DecodeWorker(camera_video, cache_frames=10, read_ahead=30, read_behind=30)


def test_worker_without_prefetch_decodes_only_requests(camera_video, monkeypatch):
    from pop3d.video.worker import DecodeWorker

    delivered = []
    with DecodeWorker(camera_video, prefetch=False, cache_frames=4, full_cache_frames=2,
                      on_full=lambda c, n, img: delivered.append((n, img.shape))) as w:
        walks = []
        real_walk = w._reader.walk
        monkeypatch.setattr(w._reader, "walk", lambda n: walks.append(n) or real_walk(n))
        assert read_barcode(w.read(50, full=True)) == 50
        assert w.request_full(50) is not None  # cached now
        assert read_barcode(w.read(51)) == 51
        assert w.wait_idle(30)
        assert walks == [50, 51] and sorted(w.cache.keys()) == [50, 51]
        assert delivered == [(50, (240, 320, 3))]


def test_duplicate_request_decodes_once_and_answers_twice(camera_video, monkeypatch):
    from pop3d.video.worker import DecodeWorker

    gate, delivered = threading.Event(), []

    def on_frame(c, n, img):
        delivered.append(n)
        gate.wait(30)

    with DecodeWorker(camera_video, on_frame=on_frame, prefetch=False, cache_frames=4) as w:
        walks = []
        real_walk = w._reader.walk
        monkeypatch.setattr(w._reader, "walk", lambda n: walks.append(n) or real_walk(n))
        w.request(33)
        while not delivered:
            threading.Event().wait(0.005)
        assert w.request(33) is not None  # already cached: no second callback needed
        w._pending = 33  # a second request that raced the first decode
        with w._cond:
            w._cond.notify_all()
        gate.set()
        assert w.wait_idle(30)
        assert walks == [33] and delivered == [33, 33]


def test_read_ahead_waits_for_the_prefetch_delay(tmp_path):
    """No read-ahead decode starts within prefetch_delay of a request; it does after."""
    import time

    from pop3d.video.testvideo import write_test_video
    from pop3d.video.worker import DecodeWorker

    path = write_test_video(tmp_path / "d.mp4", 40, (160, 96))
    with DecodeWorker(path, read_ahead=5, read_behind=0, cache_frames=20, threads=1,
                      prefetch_delay=0.5) as w:
        w.read(0)
        w.request(0)
        time.sleep(0.1)
        assert w.get(3) is None  # held off
        assert w.wait_idle(timeout=10)
        assert w.get(3) is not None  # filled once the delay passed
