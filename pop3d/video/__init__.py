"""Frame-exact video access without Qt: index sidecars, reader, cache, decode workers, proxies,
full-resolution crops, and the one probe/scan/writer of :mod:`pop3d.video.probe`.

Frame n is always the n-th frame in presentation order of the file (from the
packet timestamps), never time x fps. See ``docs/video.md``.

The names below load lazily: :mod:`pop3d.video.probe` alone must not import PyAV and
OpenCV (the reader, index and proxies do), since ``pop3d --help`` imports it.
"""

from __future__ import annotations

from ..lazy import lazy_exports

_API = {
    "Crop": "crops", "CropPrefetcher": "crops", "crop_at": "crops", "crop_bounds": "crops",
    "DecodeWorker": "worker",
    "FrameCache": "cache",
    "ProxyCancelled": "proxy", "find_proxy": "proxy", "make_proxies": "proxy", "make_proxy": "proxy",
    "VideoIndex": "index", "build_index": "index", "load_index": "index",
    "VideoReader": "reader", "convert_frame": "reader",
    "read_barcode": "testvideo", "write_test_video": "testvideo",
    "VideoInfo": "probe", "probe_video": "probe", "iter_frames": "probe", "h264_writer": "probe",
}

__all__ = sorted(_API)

__getattr__, __dir__ = lazy_exports(__name__, _API, globals())
