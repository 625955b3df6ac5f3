"""Anipose round trip with aniposelib itself, in its own virtual environment (figures printed).

aniposelib needs opencv-contrib-python (and pulls numba), which clash with the
opencv-python-headless that pop3d installs, so it cannot live in pop3d's
environment. This script

1. builds (once) a virtual environment with aniposelib (default
   ``~/.cache/pop3d/aniposelib-venv``; ``--venv DIR`` to choose);
2. writes an Anipose ``calibration.toml`` with pop3d (3 cameras with skew-free
   K, 5 distortion coefficients, a 3D rig) and projects random world points
   with ``pop3d.camera.Camera.project``;
3. in the aniposelib environment: ``CameraGroup.load`` + ``project`` of the
   same points, then ``CameraGroup.dump`` of what it loaded, and a
   ``FisheyeCamera`` group dumped too;
4. back in pop3d: reads aniposelib's dump, and the fisheye file (which pop3d
   must refuse with one clear line), and prints

   * max |pop3d - aniposelib| projection difference, px;
   * max parameter difference after aniposelib's dump -> pop3d's read;
   * the fisheye refusal message.

Run (needs network access for the first ``pip install``; a few minutes)::

    .venv/bin/python benchmarks/bench_roundtrip_aniposelib.py [--venv DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO)]

PACKAGES = ["aniposelib", "opencv-contrib-python", "numpy", "toml"]

CHILD = r"""
import json, sys
import numpy as np
from aniposelib.cameras import CameraGroup, FisheyeCamera
src, pts_file, out_dir = sys.argv[1:4]
group = CameraGroup.load(src)
X = np.load(pts_file)
proj = np.stack([cam.project(X).reshape(-1, 2) for cam in group.cameras])
np.save(out_dir + "/aniposelib_proj.npy", proj)
group.dump(out_dir + "/aniposelib_dump.toml")
fish = CameraGroup([FisheyeCamera(name="F", size=(1280, 1024),
                                  matrix=np.array([[520.0, 0, 640], [0, 520, 512], [0, 0, 1]]),
                                  dist=np.array([0.04, -0.01, 0.003, -0.0006]))])
fish.dump(out_dir + "/aniposelib_fisheye.toml")
print(json.dumps({"cameras": [c.get_name() for c in group.cameras]}))
"""


def _venv_python(root: Path) -> Path:
    py = root / ("Scripts/python.exe" if sys.platform == "win32" else "bin/python")
    if not py.exists():
        print(f"building {root} with {', '.join(PACKAGES)} ...", flush=True)
        venv.create(root, with_pip=True, clear=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", *PACKAGES], check=True)
    return py


def _cameras():
    from pop3d.camera import Camera

    rng = np.random.default_rng(4)
    cams = []
    for i in range(3):
        K = np.array([[2600.0 + 20 * i, 0, 1919.5 + i], [0, 2590.0 - 10 * i, 1079.5 - i], [0, 0, 1]])
        dist = np.array([0.03, -0.06, -0.002, 0.0025, 0.05]) * (1 + 0.1 * i)
        rvec = rng.normal(0, 0.3, 3)
        tvec = np.array([100.0 * i - 100, -50.0, 3500.0])
        cams.append(Camera(K, dist, rvec, tvec, (3840, 2160), f"Cam{i + 1}"))
    return cams


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--venv", type=Path, default=Path.home() / ".cache" / "pop3d" / "aniposelib-venv")
    args = ap.parse_args()
    from pop3d.calib.formats import read_anipose_toml, write_anipose_toml
    from pop3d.errors import FormatError

    py = _venv_python(args.venv)
    cams = _cameras()
    X = np.random.default_rng(5).uniform([-800, -800, 0], [800, 800, 600], (500, 3))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_anipose_toml(tmp / "pop3d.toml", cams)
        np.save(tmp / "points.npy", X)
        r = subprocess.run([str(py), "-c", CHILD, str(tmp / "pop3d.toml"), str(tmp / "points.npy"), str(tmp)],
                           capture_output=True, text=True)
        if r.returncode:
            print(r.stderr)
            return 1
        theirs = np.load(tmp / "aniposelib_proj.npy")
        ours = np.stack([c.project(X) for c in cams])
        print(f"aniposelib cameras: {json.loads(r.stdout.splitlines()[-1])['cameras']}")
        print(f"projection pop3d vs aniposelib: max {np.abs(ours - theirs).max():.3g} px over {X.shape[0]} points x {len(cams)} cameras")
        back = read_anipose_toml(tmp / "aniposelib_dump.toml")
        diff = max(float(np.abs(getattr(a, f) - getattr(b, f)).max()) for a, b in zip(cams, back)
                   for f in ("K", "dist", "rvec", "tvec"))
        print(f"aniposelib dump -> pop3d read: max parameter difference {diff:.3g}")
        try:
            read_anipose_toml(tmp / "aniposelib_fisheye.toml")
            print("fisheye: READ AS PINHOLE (wrong)")
        except FormatError as exc:
            print(f"fisheye: refused: {exc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
