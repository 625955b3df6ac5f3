"""Frame-exact video access without Qt: index sidecars, reader, cache, decode workers, proxies,
full-resolution crops.

Frame n is always the n-th frame in presentation order of the file (from the
packet timestamps), never time x fps. See ``docs/video.md``.
"""

from pop3d.video.cache import FrameCache
from pop3d.video.crops import Crop, CropPrefetcher, crop_at, crop_bounds
from pop3d.video.index import VideoIndex, build_index, load_index
from pop3d.video.proxy import ProxyCancelled, find_proxy, make_proxies, make_proxy
from pop3d.video.reader import VideoReader, convert_frame
from pop3d.video.testvideo import read_barcode, write_test_video
from pop3d.video.worker import DecodeWorker

__all__ = ["Crop", "CropPrefetcher", "DecodeWorker", "FrameCache", "ProxyCancelled", "VideoIndex",
           "VideoReader", "build_index", "convert_frame", "crop_at", "crop_bounds", "find_proxy",
           "load_index", "make_proxies", "make_proxy", "read_barcode", "write_test_video"]
