"""``pop3d assemble RAW_TRIAL --out ROOT``: a recording's raw materials -> a sequence ready to annotate."""

from __future__ import annotations

import sys
from pathlib import Path

from ..species import default_species, read_species
from . import print_json

__all__ = ["register"]


def register(subparsers) -> None:
    """Add the ``assemble`` sub-command."""
    p = subparsers.add_parser(
        "assemble", help="build a sequence (published layout) from videos, a mo-cap export, board views and clicks",
        description="Read RAW_TRIAL (videos/*CamN*.mp4, mocap/<trial>.csv or .c3d, board/CamN/ ChArUco views, "
                    "marker_clicks.csv: camera,frame,subject,marker,x,y), calibrate each camera's intrinsics, import "
                    "the mo-cap, synchronise each video from the LED flashes, solve each camera's pose from the "
                    "clicks, check the sync by reprojecting the clicked markers, and write the sequence under ROOT "
                    "(metadata row, CalibrationInfo pickles, SyncArrays, Raw3DTrackingData.csv, .mp templates, "
                    "species, sidecar). Prints a quality report per step; a step that is not good enough stops "
                    "the command with the reason (exit 4) and nothing is written.")
    p.add_argument("raw", type=Path, metavar="RAW_TRIAL", help="folder with the raw materials of one recording")
    p.add_argument("--out", type=Path, required=True, help="dataset root to write the sequence into")
    p.add_argument("--species", help="species name (pigeon) or a species TOML (default pigeon)")
    p.add_argument("--board", default="8x11", help="ChArUco squares across x down (default 8x11)")
    p.add_argument("--square-mm", type=float, default=24.0, help="square side, mm (default 24)")
    p.add_argument("--marker-mm", type=float, default=18.75, help="marker side, mm (default 18.75)")
    p.add_argument("--dictionary", default="DICT_4X4_1000", help="ArUco dictionary (default DICT_4X4_1000)")
    p.add_argument("--clicks", type=Path, help="clicks CSV (default RAW_TRIAL/marker_clicks.csv)")
    p.add_argument("--led-box", default="auto",
                   help="auto (find the flashing LED in each video) or x,y,w,h px for every camera (default auto)")
    p.add_argument("--mapping", type=Path,
                   help="mo-cap labels -> the plan's bodies and markers: CSV label,body,marker (or label,bird,marker)")
    p.add_argument("--sync-object", help="subject of the LED sync object in the mo-cap (default: found)")
    p.add_argument("--markers-in-video", action="store_true",
                   help="also find every mo-cap marker in the videos (against the static background, near their "
                        "projections) and refine all cameras' poses, time offsets and drifts together on them "
                        "(reads each video twice more; the drift, theirs and the flashes' combined, is reported "
                        "with its 1-sigma and identified when 3 sigma is within 20 ppm)")
    p.add_argument("--trial", help="trial name SequenceS_nNN_DDMMYYYY (default: the RAW_TRIAL folder's name)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=run)


def _species(text):
    if text is None or text.strip().lower() == default_species().name.lower():
        return default_species()
    return read_species(Path(text))


def run(args) -> int:
    """Assemble; exit 0, or 4 with the reason when a step is not good enough."""
    from ..assemble import assemble, parse_led_box  # pandas, scipy: deferred, +0.6 s on `pop3d --help`
    from ..calib import charuco  # cv2: deferred, +0.1 s on `pop3d --help` (-X importtime)

    sx, sy = charuco.parse_squares(args.board)
    spec = charuco.BoardSpec(sx, sy, args.square_mm, args.marker_mm, args.dictionary)
    box = parse_led_box(args.led_box)
    res = assemble(args.raw, args.out, species=_species(args.species), spec=spec, clicks=args.clicks,
                   led_box=box, trial=args.trial, sync_object=args.sync_object, blobs=args.markers_in_video, mapping=args.mapping,
                   progress=None if args.json else (lambda s: print(f"... {s}", file=sys.stderr, flush=True)))
    if args.json:
        print_json(res.summary())
        return 0
    for rep in res.reports:
        print(rep.line())
        for w in rep.warnings:
            print(f"  warning: {w}")
    print(f"wrote {res.seq_dir} ({len(res.written)} files)")
    return 0
