"""``pop3d synth OUT``: write a synthetic 3D-POP session with ground truth."""

from __future__ import annotations

from pathlib import Path

from ..errors import Pop3dError
from ..synth import run_synthesis
from . import print_json, size_type

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser(
        "synth", help="write a synthetic session (published layout + GroundTruth/)",
        description="Simulate pigeons walking in the 3D-POP arena: four calibrated cameras, "
                    "100 Hz mo-cap with jitter, dropouts, label swaps and corrupted poses, "
                    "LED sync, rendered H.264 videos, simulated DLC predictions, and the ground "
                    "truth of all of it (see docs/synthetic.md).")
    p.add_argument("out", type=Path, help="dataset root to write (created if needed)")
    p.add_argument("--birds", type=int, default=3, help="number of birds, 1-12 (default 3)")
    p.add_argument("--seconds", type=float, default=20.0,
                   help="video duration in s, 0.5-1200 (default 20); the ~5 s LED period is adjusted "
                        "to divide it, and the video runs from flash to flash")
    p.add_argument("--seed", type=int, default=1, help="random seed; output is deterministic")
    p.add_argument("--resolution", type=size_type, default=(3840, 2160), metavar="WxH",
                   help="image size (default 3840x2160; K scales with it)")
    p.add_argument("--faults", type=float, default=0.03, metavar="FRACTION",
                   help="share of video frames with a corrupted mo-cap pose (default 0.03)")
    p.add_argument("--jitter", type=float, default=0.3, metavar="MM",
                   help="mo-cap marker noise sigma per axis in mm (default 0.3)")
    p.add_argument("--detector-sigma", type=float, default=3.0, metavar="PX",
                   help="simulated detector noise for a typical bird at 4K, px (default 3)")
    p.add_argument("--species", type=Path, default=None, help="species TOML (default pigeon)")
    p.add_argument("--sequence", type=int, default=1, help="sequence number (default 1)")
    p.add_argument("--no-video", action="store_true", help="skip rendering the videos (fast)")
    p.add_argument("--workers", type=int, default=2,
                   help="processes rendering cameras in parallel (default 2)")
    p.add_argument("--raw", action="store_true",
                   help="also write the raw materials of the recording to OUT/raw/<trial>/: videos/, "
                        "mocap/<trial>.csv (Vicon Nexus), board/CamN/ (ChArUco views), marker_clicks.csv "
                        "(input of `pop3d assemble`)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.out.exists() and not args.out.is_dir():
        raise Pop3dError(f"{args.out}: exists and is not a folder")
    seq_dir, summary = run_synthesis(
        args.out, birds=args.birds, seconds=args.seconds, seed=args.seed,
        resolution=args.resolution, faults=args.faults, video=not args.no_video,
        species=args.species, progress=not (args.no_progress or args.json), jitter=args.jitter,
        sigma_px=args.detector_sigma, sequence=args.sequence, workers=max(1, args.workers))
    if args.raw:
        from ..synth.raw import write_raw  # cv2, pandas: deferred, +0.6 s on `pop3d --help`

        summary["raw"] = str(write_raw(seq_dir, args.out, seed=args.seed))
    if args.json:
        print_json(summary)
    else:
        f = summary["faults"]
        print(f"wrote {seq_dir}")
        print(f"  {len(summary['birds'])} birds ({', '.join(summary['birds'])}), "
              f"{len(summary['cameras'])} cameras {summary['resolution'][0]}x{summary['resolution'][1]}, "
              f"{summary['video_frames']} video frames at 29.97 fps, "
              f"{summary['mocap_frames']} mo-cap frames at 100 Hz")
        print("  faults (mo-cap rows): " + ", ".join(f"{k} {v}" for k, v in sorted(f.items())))
        print(f"  videos: {'yes' if summary['video'] else 'no (--no-video)'}; "
              f"took {summary['seconds']:.1f} s")
        if args.raw:
            print(f"  raw materials: {summary['raw']}")
    return 0
