"""Export speed: images/s for crops from 4K video, against the decode limit of this machine.

Usage::

    .venv/bin/python benchmarks/bench_export.py [--frames 60] [--birds 5] [--size 3840x2160]

Writes a numbered 4K H.264 test video (B-frames, GOP 30) in a temporary folder, then measures

1. decode only: ``VideoReader.frames()`` over every frame (the ceiling for any export);
2. decode + BGR conversion (what the exporter does per frame);
3. image extraction of an export (256 px JPEG crops of every bird in view), every
   frame, one camera, 1 job; the ceiling is (decode + BGR frames/s) x crops per frame;
4. the same every 5th frame (the decoder still decodes every frame of a GOP);
5. full-frame JPEG export, every frame.

Prints one line per figure. Numbers depend on the machine load: run it alone.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def _decode(path, convert: bool) -> float:
    from pop3d.video.reader import VideoReader, convert_frame

    t = time.perf_counter()
    n = 0
    with VideoReader(path) as r:
        for _, frame in r.frames():
            if convert:
                convert_frame(frame, format="bgr24")
            n += 1
    return n / (time.perf_counter() - t)


def _export(video, frames, birds, size, crop: bool, every: int, out: Path) -> tuple[float, int]:
    """Images/s of the image extraction alone (selection and label writing excluded)."""
    from pop3d.export.coco import coco_image_name
    from pop3d.export.demo import demo_source
    from pop3d.export.images import ImageSettings, extract_images
    from pop3d.export.records import CropSettings, build_records
    from pop3d.export.select import SelectOptions, select

    src = demo_source(frames, birds, size=size)
    src.video_paths = [video] * len(src.camera_names)
    sel = select([src], SelectOptions(cameras=("Cam1",), crop=crop, every=every,
                                      max_overlap=None, exclude_partial=False))
    records = build_records(sel, CropSettings(margin=0.25, size=256))
    for r in records:
        r.file_name = coco_image_name(r, "jpg")
    t = time.perf_counter()
    counts = extract_images(records, [src], out, ImageSettings(format="jpg", jobs=1))
    return counts["written"] / (time.perf_counter() - t), counts["written"]


def occlusion_agreement(seq_dir) -> None:
    """Print how often the estimated visibility matches a synthetic session's ground truth."""
    import numpy as np

    import pop3d
    from pop3d.export.occlusion import estimate_occlusion
    from pop3d.export.source import in_image_mask

    seq = pop3d.read_sequence(seq_dir)
    sp = seq.species
    hidden = ~np.load(Path(seq_dir) / "GroundTruth" / "visibility.npz")["visibility"]
    kp = seq.points3d[:, :, sp.keypoint_point_index]
    inside = in_image_mask(seq.points2d[:, :, :, sp.keypoint_point_index],
                           [c.size for c in seq.cameras])
    for label, own in (("other birds only", False), ("other birds + own body", True)):
        est = estimate_occlusion(seq.cameras, kp, sp, seq.points3d, self_occlusion=own)
        g, e = hidden[inside], est[inside]
        print(f"occlusion rule, {label}: agreement {(g == e).mean():.3f} on {g.size} in-image "
              f"keypoints (true occluded {g.mean():.3f}, estimated {e.mean():.3f})")
        if own:
            per = []
            for k, n in enumerate(sp.keypoint_names):
                m = inside[..., k]
                per.append(f"{n} {(hidden[..., k][m] == est[..., k][m]).mean():.2f}")
            print("  per keypoint: " + ", ".join(per))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--birds", type=int, default=5)
    ap.add_argument("--size", default="3840x2160")
    ap.add_argument("--video", type=Path, help="reuse this test video (written if missing)")
    ap.add_argument("--occlusion-session", type=Path, metavar="SEQ",
                    help="only compare the occlusion rule with a `pop3d synth` session's truth")
    args = ap.parse_args()
    if args.occlusion_session:
        occlusion_agreement(args.occlusion_session)
        return
    size = tuple(int(v) for v in args.size.split("x"))
    from pop3d.video.testvideo import write_test_video

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        video = args.video or tmp / "bench-Cam1.mp4"
        if not video.exists():
            t = time.perf_counter()
            write_test_video(video, args.frames, size, gop=30, crf=23)
            print(f"wrote {args.frames} frames {size[0]}x{size[1]} in "
                  f"{time.perf_counter() - t:.1f} s")
        print(f"decode only:           {_decode(video, False):6.1f} frames/s")
        print(f"decode + BGR:          {_decode(video, True):6.1f} frames/s")
        rate, n = _export(video, args.frames, args.birds, size, True, 1, tmp / "crops")
        print(f"crop export, every frame:   {rate:6.1f} images/s ({n} crops, "
              f"{rate * args.frames / max(n, 1):.1f} frames/s)")
        rate5, n5 = _export(video, args.frames, args.birds, size, True, 5, tmp / "crops5")
        print(f"crop export, every 5th:     {rate5:6.1f} images/s ({n5} crops)")
        ratef, nf = _export(video, args.frames, args.birds, size, False, 1, tmp / "full")
        print(f"full-frame JPEG export:     {ratef:6.1f} images/s ({nf} frames)")


if __name__ == "__main__":
    main()
