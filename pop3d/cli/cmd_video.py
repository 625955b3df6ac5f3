"""`pop3d proxies` and `pop3d video-index`: proxies and frame indexes of videos."""

from __future__ import annotations

import sys
from pathlib import Path

from pop3d.errors import Pop3dError

from ..progress import progress_bar as tqdm  # only on a terminal
from . import print_json

__all__ = ["register"]


def register(subparsers) -> None:
    """Add the ``proxies`` and ``video-index`` sub-commands."""
    p = subparsers.add_parser(
        "proxies", help="make low-resolution playback proxies of a sequence's videos",
        description="Make 960-px H.264 proxies (frames 1:1 with the originals) of every camera "
                    "video of SEQUENCE, in its workspace (POP3DAP_Data/proxies/). Existing "
                    "current proxies are kept. About 1 minute per minute of 4K video on 2 cores.")
    p.add_argument("sequence", type=Path, help="sequence folder")
    p.add_argument("--width", type=int, default=960, help="proxy width in px (default 960)")
    p.add_argument("--workspace", type=Path, default=None,
                   help="write into this folder instead of <sequence>/POP3DAP_Data")
    p.add_argument("--force", action="store_true", help="remake existing proxies")
    p.add_argument("--threads", default="auto",
                   help="decoder/encoder threads: auto (default) or a number "
                        "(1 leaves a core free)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=run_proxies)

    q = subparsers.add_parser(
        "video-index", help="build or check the frame index (timestamps, keyframes) of videos",
        description="Index every frame of VIDEO by its presentation timestamp (frame n = n-th "
                    "frame in display order), store it in a sidecar next to the video (or in "
                    "~/.cache/pop3d when that folder is read-only) and report frame count, "
                    "frame rate, keyframes and timestamp gaps (dropped frames).")
    q.add_argument("videos", type=Path, nargs="+", metavar="VIDEO", help="video file(s)")
    q.add_argument("--rebuild", action="store_true", help="ignore existing sidecars")
    q.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    q.set_defaults(func=run_video_index)


def _threads(value: str):
    if value == "auto":
        return "auto"
    try:
        n = int(value)
    except ValueError:
        raise Pop3dError(f"--threads: expected 'auto' or a number, got {value!r}") from None
    if n < 1:
        raise Pop3dError(f"--threads: must be >= 1, got {n}")
    return n


def run_proxies(args) -> int:
    """Make the proxies of one sequence; exit code 0."""
    from ..video.proxy import make_proxies, proxy_path  # av, cv2: deferred, +0.2 s on `pop3d --help`
    from ..workspace import Workspace  # psygnal: deferred, +0.07 s on `pop3d --help`

    threads = _threads(args.threads)
    if args.width < 16 or args.width % 2:
        raise Pop3dError(f"--width: must be an even number >= 16, got {args.width}")
    videos = _sequence_videos(args.sequence)
    ws = Workspace(args.sequence, args.workspace)
    before = {v: proxy_path(ws, v, args.width).exists() for v in videos}
    with tqdm(total=0, unit="frame", desc="proxies", file=sys.stderr,
              disable=None) as bar:
        def progress(done, total):
            bar.total = total
            bar.update(done - bar.n)
        proxies = make_proxies(videos, ws, args.width, progress=progress, force=args.force,
                               threads=threads)
    summary = {"sequence": str(args.sequence), "width": args.width, "proxies": [
        {"video": str(v), "proxy": str(p), "made": args.force or not before[v]}
        for v, p in zip(videos, proxies)]}
    _emit(args, summary, [f"{p}" + ("" if s["made"] else " (existing)")
                          for p, s in zip(proxies, summary["proxies"])])
    return 0


def _sequence_videos(sequence: Path) -> list[Path]:
    from ..io.dataset import read_sequence  # pandas: deferred, +0.45 s on `pop3d --help`

    seq = read_sequence(sequence)
    videos = [Path(v) for v in seq.video_paths if v is not None and Path(v).exists()]
    if not videos:
        raise Pop3dError(f"{sequence}: no camera videos found (expected Videos/<trial>-CamN.mp4)")
    return videos


def run_video_index(args) -> int:
    """Index videos and report what was found; exit code 0."""
    from ..video.index import load_index, sidecar_path  # av, cv2: deferred, +0.2 s on `pop3d --help`


    records, lines = [], []
    for video in args.videos:
        with tqdm(total=0, unit="B", unit_scale=True, desc=Path(video).name, file=sys.stderr,
                  disable=None, leave=False) as bar:
            def progress(done, total):
                bar.total = total
                bar.update(done - bar.n)
            idx = load_index(video, rebuild=args.rebuild, progress=progress)
        keys = idx.key_indices
        gop = int(max(1, round(float(sum(keys[1:] - keys[:-1]) / max(1, len(keys) - 1)))))
        side = sidecar_path(video)
        rec = {"video": str(video), "frames": idx.n_frames, "fps": float(idx.fps),
               "fps_exact": f"{idx.fps.numerator}/{idx.fps.denominator}",
               "size": list(idx.size), "codec": idx.codec,
               "start_time_s": float(idx.pts[0] * idx.time_base),
               "duration_s": float(idx.times[-1]) if idx.n_frames else 0.0,
               "keyframes": int(keys.size), "mean_gop": gop,
               "gaps_after_frames": (idx.gaps() - 1).tolist(),
               "sidecar": str(side if side.exists() else sidecar_path(video, in_cache=True))}
        records.append(rec)
        lines.append(f"{video}: {rec['frames']} frames, {rec['fps_exact']} fps "
                     f"({rec['fps']:.3f}), {idx.size[0]}x{idx.size[1]} {idx.codec}, start "
                     f"{rec['start_time_s']:.3f} s, {rec['keyframes']} keyframes (GOP ~{gop}), "
                     f"{len(rec['gaps_after_frames'])} timestamp gap(s)"
                     + (f" after frames {rec['gaps_after_frames'][:10]}" if rec["gaps_after_frames"]
                        else ""))
    _emit(args, {"videos": records}, lines)
    return 0


def _emit(args, summary: dict, lines: list[str]) -> None:
    if args.json:
        print_json(summary)
    else:
        print("\n".join(lines))
