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

Labels only (issue 15: COCO at 36,000 frames x 10 birds)::

    .venv/bin/python benchmarks/bench_export.py --labels SEQ [--workspace WS] [--baseline REV]

runs ``pop3d export SEQ --format coco --no-images`` as its own process and prints its
wall time, CPU time (user + system) and peak RSS (``os.wait4``) with the load average;
with ``--baseline REV`` the same export with the code of git revision REV first (the
tree of REV extracted into a temporary folder), then whether ``annotations.json`` and
``images.csv`` are byte-identical.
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


def _timed_export(code: Path, seq: Path, workspace, out: Path) -> tuple[float, float, float, int]:
    """(wall s, CPU s, peak RSS GiB, exit code) of one labels-only COCO export with ``code``."""
    import os
    import shutil
    import subprocess
    import sys

    shutil.rmtree(out, ignore_errors=True)
    argv = [sys.executable, "-m", "pop3d", "export", str(seq), "--format", "coco", "--no-images",
            "--out", str(out)] + (["--workspace", str(workspace)] if workspace else [])
    env = {**os.environ, "PYTHONPATH": str(code)}
    t = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, cwd=code, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    rc = os.waitstatus_to_exitcode(status)
    if rc:
        print(f"  exit {rc}: {proc.stderr.read().decode(errors='replace').strip()[-400:]}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 2**20, rc


def labels(seq: Path, workspace, baseline: str | None) -> None:
    """Print the figures of the labels-only COCO export (and of a baseline revision)."""
    import os
    import subprocess

    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = [("this tree", repo)]
        if baseline:
            code = tmp / "baseline"
            code.mkdir()
            tar = subprocess.run(["git", "-C", str(repo), "archive", baseline], check=True,
                                 capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(code)], input=tar, check=True)
            runs.insert(0, (f"baseline {baseline}", code))
        outs = []
        for label, code in runs:
            load = os.getloadavg()[0]
            out = tmp / f"out{len(outs)}"
            wall, cpu, rss, rc = _timed_export(code, seq, workspace, out)
            print(f"{label:>20}: {wall:6.1f} s wall, {cpu:6.1f} s CPU, peak RSS {rss:.2f} GiB, "
                  f"exit {rc} (load average {load:.1f} before; shared machine)")
            outs.append(out)
        if baseline:
            for name in ("annotations.json", "images.csv"):
                a, b = (o / name for o in outs)
                same = a.exists() and b.exists() and _same_bytes(a, b)
                print(f"{name}: {'byte-identical' if same else 'DIFFERENT'} "
                      f"({b.stat().st_size / 2**20:.0f} MiB)")


def _same_bytes(a: Path, b: Path) -> bool:
    if a.stat().st_size != b.stat().st_size:
        return False
    with a.open("rb") as fa, b.open("rb") as fb:
        while True:
            x, y = fa.read(1 << 24), fb.read(1 << 24)
            if x != y:
                return False
            if not x:
                return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--birds", type=int, default=5)
    ap.add_argument("--size", default="3840x2160")
    ap.add_argument("--video", type=Path, help="reuse this test video (written if missing)")
    ap.add_argument("--occlusion-session", type=Path, metavar="SEQ",
                    help="only compare the occlusion rule with a `pop3d synth` session's truth")
    ap.add_argument("--labels", type=Path, metavar="SEQ",
                    help="only time `pop3d export SEQ --format coco --no-images` (see above)")
    ap.add_argument("--workspace", type=Path, help="with --labels: the sequence's workspace")
    ap.add_argument("--baseline", metavar="REV",
                    help="with --labels: also run git revision REV and compare the outputs")
    args = ap.parse_args()
    if args.labels:
        labels(args.labels, args.workspace, args.baseline)
        return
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
