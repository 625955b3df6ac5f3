"""Benchmark of pop3d.video on this machine: decode, 4-view stepping, jumps, proxies, playback.

Makes its own test videos (pop3d.video.testvideo: H.264 with 2 B-frames, GOP 30,
29.97 fps, temporal noise for a realistic bitrate) in a temporary folder, or in
``--keep DIR`` to reuse them on the next run, then prints figures. Every frame
delivered is checked with its barcode, so the figures are for exact frames.

Run:  .venv/bin/python benchmarks/bench_video.py [--keep /tmp/pop3d-bench] [--quick]
Took 6-8 minutes on the shared 2-core machine at load 7-10 (making the 4K clip the first
time adds about 1 minute; the 4K jumps take most of the rest); less on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import av
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pop3d.video.proxy import make_proxy  # noqa: E402
from pop3d.video.reader import VideoReader  # noqa: E402
from pop3d.video.testvideo import read_barcode, write_test_video  # noqa: E402
from pop3d.video.worker import DecodeWorker  # noqa: E402

VIEW = (960, 540)


def _load() -> str:
    return f"[load {os.getloadavg()[0]:.1f}]"


def wait_for_quiet(limit_s: float = 120.0, load: float = 1.5) -> None:
    """Wait (up to ``limit_s``) until the 1-min load average drops below ``load``."""
    t = time.time()
    while os.getloadavg()[0] > load and time.time() - t < limit_s:
        time.sleep(5)


def _pct(a, q):
    return float(np.percentile(np.asarray(a) * 1e3, q))


def _stats(lat) -> str:
    return (f"mean {np.mean(lat) * 1e3:7.1f} ms  p50 {_pct(lat, 50):7.1f}  p95 {_pct(lat, 95):7.1f}"
            f"  max {np.max(lat) * 1e3:7.1f}  (n={len(lat)})")


def make_videos(folder: Path, quick: bool, tiny: bool = False) -> dict[str, Path]:
    """The test clips (reused when already in ``folder``)."""
    specs = {"4k": ((3840, 2160), 30 if quick else 60), "1080p": ((1920, 1080), 150)}
    if tiny:  # smoke test of this script only: figures meaningless
        specs = {"4k": ((640, 360), 60), "1080p": ((320, 180), 90)}
    out = {}
    for name, (size, n) in specs.items():
        path = folder / f"{name}_g30_{n}.mp4"
        if not path.exists():
            t = time.perf_counter()
            write_test_video(path, n, size, gop=30, noise=4, crf=20, preset="superfast")
            print(f"  made {path.name}: {n} frames in {time.perf_counter() - t:.1f} s", flush=True)
        out[name] = path
    return out


def bitrate(path: Path) -> float:
    r = VideoReader(path)
    mbps = path.stat().st_size * 8 / (r.n_frames / float(r.fps)) / 1e6
    r.close()
    return mbps


# -- 1. decode throughput ------------------------------------------------------------
class Clock:
    """Wall and process-CPU time of a block: ``fps(n)`` and ``cpu_ms(n)`` per frame."""

    def __enter__(self):
        self.t, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.t
        self.cpu = time.process_time() - self.c

    def fps(self, n: int) -> float:
        return n / self.wall

    def cpu_ms(self, n: int) -> float:
        return self.cpu / n * 1e3


def decode_pyav(path: Path, threads="auto") -> tuple[float, float]:
    """Plain PyAV decode-only (frame threading), the in-process ffmpeg: (fps, CPU ms/frame)."""
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        s.codec_context.thread_type = "AUTO"
        s.codec_context.thread_count = 0 if threads == "auto" else threads
        n = 0
        with Clock() as clock:
            for _ in c.decode(s):
                n += 1
        return clock.fps(n), clock.cpu_ms(n)


def decode_ffmpeg_binary(path: Path) -> float | None:
    """fps of ``ffmpeg -i path -f null -`` if a binary exists (system or imageio-ffmpeg)."""
    exe = shutil.which("ffmpeg")
    if exe is None:
        try:
            import imageio_ffmpeg

            exe = imageio_ffmpeg.get_ffmpeg_exe()
        except Exception:
            return None
    n = VideoReader(path).n_frames
    t = time.perf_counter()
    subprocess.run([exe, "-v", "error", "-i", str(path), "-map", "0:v:0", "-f", "null", "-"],
                   check=True)
    return n / (time.perf_counter() - t)


def decode_reader(path: Path, size=None, fmt=None) -> tuple[float, float]:
    """VideoReader sequential (decode only, or read(n) at ``size``): (fps, CPU ms/frame)."""
    with VideoReader(path) as r, Clock() as clock:
        if fmt is None:
            for _ in r.frames(0):
                pass
        else:
            for n in range(r.n_frames):
                r.read(n, size=size, format=fmt)
    return clock.fps(r.n_frames), clock.cpu_ms(r.n_frames)


# -- 4 views ---------------------------------------------------------------------
class FourViews:
    """Four DecodeWorkers (threads=1 each) and a blocking 'show frame n in all views'."""

    def __init__(self, paths, view_size=VIEW, read_ahead=30, read_behind=30, prefetch=True):
        self._cond = threading.Condition()
        self._got: dict[int, int] = {}
        self.bad = 0
        self.workers = [DecodeWorker(p, camera=c, on_frame=self._on_frame, view_size=view_size,
                                     read_ahead=read_ahead, read_behind=read_behind,
                                     cache_frames=max(300, read_ahead + read_behind + 1),
                                     threads=1, prefetch=prefetch)
                        for c, p in enumerate(paths)]

    def _on_frame(self, cam, n, img):
        with self._cond:
            self._got[cam] = (n, img)
            self._cond.notify_all()

    def show(self, n: int) -> float:
        """Request frame n in every view; seconds until all four images are available.

        The barcodes are checked afterwards (not timed); mismatches count in ``bad``.
        """
        t = time.perf_counter()
        images, waiting = [], []
        for w in self.workers:
            img = w.request(n)
            (waiting.append(w.camera) if img is None else images.append(img))
        if waiting:
            with self._cond:
                self._cond.wait_for(
                    lambda: all(self._got.get(c, (-1,))[0] == n for c in waiting), 60)
        lat = time.perf_counter() - t
        images += [self._got[c][1] for c in waiting if c in self._got]
        self.bad += sum(read_barcode(img) != n for img in images) + 4 - len(images)
        return lat

    def settle(self):
        for w in self.workers:
            w.wait_idle(120)

    def close(self):
        for w in self.workers:
            w.close()


def steps(paths, start: int, n_steps: int, hz: float = 10.0) -> tuple[list, list, int]:
    """Latencies of +1 steps then -1 steps at ``hz`` after the cache settled."""
    views = FourViews(paths)
    views.show(start)
    views.settle()
    fwd, back = [], []
    for k in range(1, n_steps + 1):
        fwd.append(views.show(start + k))
        time.sleep(1 / hz)
    views.settle()
    for k in range(n_steps - 1, -n_steps, -1):
        back.append(views.show(start + k))
        time.sleep(1 / hz)
    views.close()
    return fwd, back, views.bad


def forward_limit(readers, n: int) -> float:
    """Decode-forward limit: plain PyAV in one thread per view, keyframe seek + decode to n.

    ``readers`` are open, warmed-up VideoReaders (1 decoder thread each); only their
    containers and index are used, so this is the bare work any exact reader must do.
    """
    idx = readers[0].index
    k = idx.keyframe_before(n)
    barrier = threading.Barrier(len(readers) + 1)

    def one(r):
        c, s = r._container, r._stream
        barrier.wait()
        c.seek(int(idx.pts[k]), stream=s, backward=True, any_frame=False)
        for f in c.decode(s):
            if f.pts == idx.pts[n]:
                break

    threads = [threading.Thread(target=one, args=(r,)) for r in readers]
    for th in threads:
        th.start()
    barrier.wait()
    t = time.perf_counter()
    for th in threads:
        th.join()
    return time.perf_counter() - t


def jumps(paths, targets) -> tuple[list, list, int]:
    """Cold 4-view jump latencies and the decode-forward limits for the same targets.

    Read-ahead is off here so that each jump starts from idle decoders (with it on,
    a jump made while the window is still filling waits for at most one frame).
    """
    views = FourViews(paths, prefetch=False)
    views.show(0)
    readers = [VideoReader(p, threads=1) for p in paths]
    for r in readers:
        r.read(0)  # warm up like the workers
    lat, lim = [], []
    for n in targets:
        for w in views.workers:  # cold: forget what the cache holds
            w.cache.clear()
        lat.append(views.show(int(n)))
        lim.append(forward_limit(readers, int(n)))
    views.close()
    for r in readers:
        r.close()
    return lat, lim, views.bad


def playback(paths, n_frames: int, fps: float = 30.0) -> tuple[float, float, float, int]:
    """4-view playback paced at ``fps``: fraction of frames on time, free-run fps, CPU cores."""
    views = FourViews(paths)
    views.show(0)
    views.settle()
    on_time, period = 0, 1 / fps
    c0, t0 = time.process_time(), time.perf_counter()
    for n in range(1, n_frames):
        tick = t0 + n * period
        lat = views.show(n)
        if time.perf_counter() <= tick + period:
            on_time += 1
        time.sleep(max(0.0, tick + period - time.perf_counter()))
    cores = (time.process_time() - c0) / (time.perf_counter() - t0)
    views.show(0)
    views.settle()
    t = time.perf_counter()
    for n in range(1, n_frames):
        views.show(n)
    free = (n_frames - 1) / (time.perf_counter() - t)
    views.close()
    del lat
    return on_time / (n_frames - 1), free, cores, views.bad


def section_decode(vids) -> None:
    print("\n1. Decode throughput, one view: frames/s (CPU ms per frame)", _load())
    for name, p in vids.items():
        ff = decode_ffmpeg_binary(p)
        decode_pyav(p)  # warm-up: page cache, codec initialisation
        ref, rd, conv = decode_pyav(p), decode_reader(p), decode_reader(p, VIEW, "rgb24")
        print(f"  {name:6s} ffmpeg binary: {'%.1f' % ff if ff else 'not installed'}   "
              f"PyAV decode-only: {ref[0]:.1f} ({ref[1]:.1f} ms)   VideoReader: {rd[0]:.1f} "
              f"({rd[1]:.1f} ms; {ref[1] / rd[1]:.0%} of PyAV's speed per CPU-s)   "
              f"VideoReader -> 960x540 rgb24: {conv[0]:.1f} ({conv[1]:.1f} ms)", flush=True)


def section_proxies(vids, folder: Path) -> dict[str, Path]:
    print("\n2. Proxy creation (960 px, crf 20, g 10, no B-frames)", _load())
    proxies = {}
    for name, src in vids.items():
        n = VideoReader(src).n_frames
        with Clock() as clock:
            proxies[name] = make_proxy(src, folder / "proxies" / f"{name}-proxy.mp4", width=960)
        minutes = n / 29.97 / 60
        print(f"  {name:6s} {n} frames in {clock.wall:.1f} s: {clock.fps(n):.1f} frames/s, "
              f"{clock.wall / minutes:.0f} s wall and {clock.cpu / minutes:.0f} CPU-s per minute "
              f"of video; proxy {bitrate(proxies[name]):.1f} Mb/s", flush=True)
    return proxies


def section_steps(vids, proxies) -> None:
    print("\n3. Four views, step +1 x20 then -1 x39 at 10 Hz after settling "
          "(request -> all 4 images)", _load())
    for name, paths in (("4K originals", [vids["4k"]] * 4), ("proxies", [proxies["1080p"]] * 4)):
        n = VideoReader(paths[0]).n_frames
        fwd, back, bad = steps(paths, start=n // 2 - 5, n_steps=min(20, n // 2 - 6))
        print(f"  {name:13s} +1: {_stats(fwd)}\n  {'':13s} -1: {_stats(back)}   "
              f"wrong frames: {bad}", flush=True)


def section_jumps(vids, proxies, rng) -> None:
    print("\n4. Four views, jump to a random frame (cold cache) vs the decode-forward limit",
          _load())
    cases = (("4K originals", [vids["4k"]] * 4, 5), ("proxies", [proxies["1080p"]] * 4, 20))
    for name, paths, k in cases:
        targets = rng.integers(0, VideoReader(paths[0]).n_frames, k)
        lat, lim, bad = jumps(paths, targets)
        ratio = np.asarray(lat) / np.asarray(lim)
        print(f"  {name:13s} jump : {_stats(lat)}\n  {'':13s} limit: {_stats(lim)}\n"
              f"  {'':13s} ratio jump/limit: mean {ratio.mean():.2f}, median "
              f"{np.median(ratio):.2f}, max {ratio.max():.2f}   wrong frames: {bad}", flush=True)


def section_playback(proxies) -> None:
    print("\n5. Playback of four views from proxies at 30 fps", _load())
    n = VideoReader(proxies["1080p"]).n_frames
    ok, free, cores, bad = playback([proxies["1080p"]] * 4, n)
    print(f"  {ok:.0%} of {n - 1} frames ready on time, {cores:.2f} CPU cores used; "
          f"free-running {free:.0f} fps in all 4 views; wrong frames: {bad}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, help="folder for the test videos (reused if present)")
    ap.add_argument("--quick", action="store_true", help="shorter 4K clip")
    ap.add_argument("--tiny", action="store_true", help="tiny clips: checks the script only")
    ap.add_argument("--wait", type=float, default=30.0,
                    help="seconds to wait for a quiet machine before each section (default 30)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pop3d-bench-") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        os.environ.setdefault("POP3D_CACHE_DIR", str(folder / "cache"))
        print(f"pop3d video benchmark  (PyAV {av.__version__}, libavcodec "
              f"{av.library_versions['libavcodec']}, {os.cpu_count()} CPUs) {_load()}", flush=True)
        vids = make_videos(folder, args.quick, args.tiny)
        for name, p in vids.items():
            print(f"  {name}: {p.name}, {bitrate(p):.0f} Mb/s", flush=True)
        wait_for_quiet(args.wait)
        section_decode(vids)
        wait_for_quiet(args.wait)
        proxies = section_proxies(vids, folder)
        wait_for_quiet(args.wait)
        section_steps(vids, proxies)
        wait_for_quiet(args.wait)
        section_jumps(vids, proxies, np.random.default_rng(1))
        wait_for_quiet(args.wait)
        section_playback(proxies)
    return 0


if __name__ == "__main__":
    sys.exit(main())
