"""Video size against calibration size: refuse a mismatch, or rescale explicitly.

Keypoints are in the pixel frame of the calibration: the size recorded in the
sequence sidecar (``POP3DAP_Data/pop3d_sequence.json``, ``image_size``; the
export source's ``image_sizes``). When a sequence's video has another size (a
proxy, a re-encode, a swapped file), images cut from it would not match their
labels. Without a recorded size, a principal point far from the video's centre
(more than 20 % of the side) gives the mismatch away.

By default :func:`match_video_sizes` refuses (one line naming the video, both
sizes and ``--rescale-to-video``). With ``rescale=True`` it scales the keypoints
(``x' = (x + 0.5) s - 0.5``, :func:`pop3d.camera.scale_pixels`) and the cameras
to the video size and returns one sentence per rescaled camera for the summary.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..camera import scale_pixels
from ..errors import Pop3dError

__all__ = ["match_video_sizes"]

_CENTRE_TOLERANCE = 0.2


def _video_size(src, c: int):
    from ..io.calibration import video_size

    paths = src.video_paths or []
    p = paths[c] if c < len(paths) else None
    return video_size(p) if p and Path(p).exists() else None


def _off_centre(cam, size) -> bool:
    """The principal point is far from the centre of a ``size`` image."""
    w, h = size
    return (abs((cam.K[0, 2] + 0.5) / w - 0.5) > _CENTRE_TOLERANCE
            or abs((cam.K[1, 2] + 0.5) / h - 0.5) > _CENTRE_TOLERANCE)


def match_video_sizes(sources, rescale: bool = False):
    """Check (and with ``rescale`` fix) every camera's video size against its calibration.

    Parameters
    ----------
    sources : list of ExportSource
    rescale : bool

    Returns
    -------
    (sources, notes): the sources (rescaled copies where needed) and a list of str.

    Raises
    ------
    Pop3dError
        A mismatch without ``rescale``, or a video whose calibration size is unknown
        and whose principal point is far off its centre.
    """
    out, notes = [], []
    for src in sources:
        scale = {}
        for c, name in enumerate(src.camera_names):
            video = _video_size(src, c)
            if video is None:
                continue
            calib = tuple(int(v) for v in src.image_sizes[c])
            cam = src.cameras[c] if src.cameras else None
            if calib == tuple(video):
                if cam is not None and _off_centre(cam, video):
                    raise Pop3dError(
                        f"{src.video_paths[c]}: the {video[0]}x{video[1]} video does not match "
                        f"the calibration of {src.name} {name} (principal point "
                        f"{cam.K[0, 2]:.0f}, {cam.K[1, 2]:.0f} px is far from its centre); "
                        "use the video the calibration was made for")
                continue
            if not rescale:
                raise Pop3dError(
                    f"{src.video_paths[c]}: video is {video[0]}x{video[1]} px but the "
                    f"calibration of {src.name} {name} is {calib[0]}x{calib[1]}; keypoints "
                    "would not match the images: use the original video, or "
                    "--rescale-to-video to scale the keypoints to the video")
            scale[c] = (video[0] / calib[0], video[1] / calib[1], video)
            notes.append(f"{src.name} {name}: keypoints rescaled from the {calib[0]}x{calib[1]} "
                         f"calibration to the {video[0]}x{video[1]} video")
        out.append(_rescaled(src, scale) if scale else src)
    return out, notes


def _rescaled(src, scale: dict):
    """A copy of ``src`` with the cameras in ``scale`` ({c: (sx, sy, video)}) rescaled."""
    p2 = src.points2d.copy()
    sizes = src.image_sizes.copy()
    cams = list(src.cameras) if src.cameras else None
    for c, (sx, sy, video) in scale.items():
        p2[c] = scale_pixels(p2[c], sx, sy)
        sizes[c] = video
        if cams is not None:
            sc = cams[c].scaled(sx, sy)
            cams[c] = type(sc)(sc.K, sc.dist, sc.rvec, sc.tvec, tuple(video), sc.name)
    return dataclasses.replace(src, points2d=np.asarray(p2), image_sizes=sizes, cameras=cams)
